"""The reference's rule for references that must resolve.

`docs/_ext/api_pages.py` turns a reference that should resolve and does
not into a warning (the build runs with ``-W``), and resolves a member
written with its class's short name (```Network.closed_loop```) to the
documented member.  Oracle: the package itself (what exists, what each
public module exports, the class each short name is documented under).
"""

import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def api():
    pytest.importorskip("sphinx")
    sys.path.insert(0, str(ROOT / "docs" / "_ext"))
    try:
        import api_pages
    finally:
        sys.path.pop(0)
    return api_pages


@pytest.fixture(scope="module")
def names(api):
    return api.public_names()


@pytest.mark.parametrize("target", [
    "masndo.Network.closd_loop",          # a typo in a member
    "masndo.blocks.ndo_blok",             # a typo in a module's name
    "masndo.nowhere.thing",
])
def test_a_masndo_name_that_names_nothing_is_an_error(api, names, target):
    assert api.broken_public(target, names) == "names nothing"


@pytest.mark.parametrize("target", [
    "masndo.Network.closed_loop", "masndo.fast.fused.FusedLoop",
    "masndo.protocols.Protocol.gain_values"])
def test_a_documented_name_must_resolve(api, names, target):
    assert "which the reference documents" in api.broken_public(target,
                                                                names)


@pytest.mark.parametrize("target", [
    "params", "name",                      # parameters, written `params`
    "numpy.load", "control.interconnect",  # other projects
    "masndo.loop.metrics", "masndo.protocols.params",   # internal modules
    "masndo.loop.metrics.compute_metrics"])
def test_other_references_may_stay_text(api, names, target):
    assert api.broken_public(target, names) is None


def test_short_class_names_map_to_the_documented_class(api, names):
    classes = api.short_classes(names)
    assert classes["Network"] == "masndo.Network"
    assert classes["Protocol"] == "masndo.protocols.Protocol"
    assert classes["FusedLoop"] == "masndo.fast.fused.FusedLoop"
    import masndo
    for short, full in classes.items():
        assert api.lookup(full).__name__ == short
        assert full in names
    assert set(classes) >= {n for n in masndo.__all__
                            if isinstance(getattr(masndo, n), type)
                            and not issubclass(getattr(masndo, n),
                                               BaseException)}


def test_members_of_internal_bases_are_documented_with_the_class(api,
                                                                  names):
    """`FMUPlant.close` is defined on an internal base no page documents,
    so FMUPlant's page does; a public base's members stay on its page."""
    inherited = api.internal_inherited(names)
    assert inherited["masndo.fmu.FMUPlant"] == ["close", "closed", "log",
                                                "unzipdir"]
    assert inherited["masndo.fmu.FMUSlave"] == ["close", "closed", "log",
                                                "unzipdir"]
    assert "masndo.protocols.Corrected" not in inherited   # DSCProtocol's
