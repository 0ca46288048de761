"""Every function and class of the public API has type hints and a numpydoc
docstring whose example runs.

The public API is what each module of `masndo.PUBLIC_MODULES` exports (its
``__all__``), each object checked once, under the module whose reference
page documents it (``docs/_ext/api_pages.home``: ``masndo.Protocol`` is
checked as ``masndo.protocols.Protocol``);
error classes are left to the troubleshooting page's table.  For each:

- its signature (a class: its ``__init__``'s) annotates every parameter,
  and a function its return; a class's own public methods and properties
  annotate theirs;
- numpydoc parses its docstring with no warning, with a ``Parameters``
  section naming exactly the signature's parameters, a ``Returns`` (or
  ``Yields``) section for a function that returns something, a
  ``Raises`` section (the errors a call, or a class's construction and
  public methods, can raise, each with when; `RAISE_NOTHING` lists the
  few that raise nothing of their own, with why) and an ``Examples``
  section;
- the examples run as doctests (`doctest.ELLIPSIS` and
  `doctest.NORMALIZE_WHITESPACE`), in a temporary folder: their printed
  values are the oracle, written from the objects' documented behaviour.

`mypy` checks the hints against the code (``.ci/typecheck``).
"""

import doctest
import importlib
import inspect
import os
import warnings

import sys
from pathlib import Path

import pytest

import masndo

# the reference's rule for the module that documents a name (`home`)
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "docs" / "_ext"))
import api_pages  # noqa: E402
sys.path.pop(0)


def _public():
    """``[(qualified name, object)]``, each object once."""
    seen, out = set(), []
    for modname in masndo.PUBLIC_MODULES:
        mod = importlib.import_module(modname)
        for name in mod.__all__:
            obj = getattr(mod, name)
            if not (inspect.isfunction(obj) or inspect.isclass(obj)):
                continue
            if inspect.isclass(obj) and issubclass(obj, BaseException):
                continue
            if id(obj) in seen:
                continue
            seen.add(id(obj))
            out.append((f"{api_pages.home(obj, name, modname)}.{name}", obj))
    return sorted(out, key=lambda item: item[0])


PUBLIC = _public()
IDS = [name for name, _ in PUBLIC]


def _signature(obj):
    """The signature a user calls: a class's ``__init__``'s (without
    ``self``); a dataclass's generated one counts."""
    if inspect.isclass(obj):
        init = obj.__dict__.get("__init__") or next(
            (c.__dict__["__init__"] for c in obj.__mro__[1:]
             if "__init__" in c.__dict__), None)
        if init is None or init is object.__init__:
            return inspect.Signature([])
        sig = inspect.signature(init)
        return sig.replace(parameters=list(sig.parameters.values())[1:])
    return inspect.signature(obj)


def _doc(obj):
    from numpydoc.docscrape import ClassDoc, FunctionDoc
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        if inspect.isclass(obj):
            return ClassDoc(obj, config={"show_class_members": False})
        return FunctionDoc(obj)


@pytest.mark.parametrize("name,obj", PUBLIC, ids=IDS)
def test_signature_has_type_hints(name, obj):
    sig = _signature(obj)
    missing = [p.name for p in sig.parameters.values()
               if p.annotation is inspect.Parameter.empty]
    assert not missing, f"{name}: parameters without a type hint: {missing}"
    if not inspect.isclass(obj):
        assert sig.return_annotation is not inspect.Signature.empty, \
            f"{name}: no return type hint"


CLASSES = [(name, obj) for name, obj in PUBLIC if inspect.isclass(obj)]


#: members public classes inherit from masndo's internal bases, which
#: their pages document (the reference's rule)
INHERITED = api_pages.internal_inherited(api_pages.public_names())


def _methods(name, cls):
    """``{name: function}`` of the public methods and properties `cls`
    defines itself or inherits from masndo's internal bases (those of a
    public base are checked there)."""
    out = {}
    members = dict(cls.__dict__)
    members.update({k: inspect.getattr_static(cls, k)
                    for k in INHERITED.get(name, ())})
    for key, value in members.items():
        if key.startswith("_"):
            continue
        if isinstance(value, (staticmethod, classmethod)):
            value = value.__func__
        elif isinstance(value, property):
            value = value.fget
        if inspect.isfunction(value):
            out[key] = value
    return out


@pytest.mark.parametrize("name,cls", CLASSES, ids=[n for n, _ in CLASSES])
def test_public_methods_have_type_hints(name, cls):
    missing = []
    for key, fn in _methods(name, cls).items():
        sig = inspect.signature(fn)
        bare = [p.name for p in list(sig.parameters.values())
                if p.name not in ("self", "cls")
                and p.annotation is inspect.Parameter.empty]
        if bare or sig.return_annotation is inspect.Signature.empty:
            missing.append(f"{key} ({', '.join(bare) or 'return'})")
    assert not missing, f"{name}: methods without type hints: {missing}"


#: Public objects with no Raises section, and why: what they are given is
#: checked where it is made, and nothing of theirs raises.
RAISE_NOTHING = {
    "masndo.analysis.design.DesignReport": "made by check_design",
    "masndo.blocks.Sinusoid": "its values are checked by SumOfSinusoids "
                              "(per value, once, for 10^5 agents)",
    "masndo.fast.batch.BatchResult": "made by simulate_batch and "
                                     "run_monte_carlo",
    "masndo.fast.batch.metrics_from_accumulators":
        "reads the accumulators masndo.loop.metrics.accumulate fills",
    "masndo.fast.fused.MetricsResult": "made by FusedLoop.simulate_metrics",
    "masndo.protocols.Block": "checked by Protocol.definition, which "
                              "raises for it",
    "masndo.protocols.parameter_entries": "reads a definition "
                                          "Protocol.definition made",
    "masndo.studies.sweeps.plan_tasks": "reads a sweep parse_sweep checked",
}


@pytest.mark.parametrize("name,obj", PUBLIC, ids=IDS)
def test_docstring_has_numpydoc_sections(name, obj):
    doc = _doc(obj)
    sig = _signature(obj)
    params = [p.name for p in sig.parameters.values()]
    documented = [n.strip() for item in doc["Parameters"]
                  for n in item.name.replace("*", "").split(",")]
    assert sorted(documented) == sorted(params), \
        f"{name}: Parameters documents {documented}, the signature has " \
        f"{params}"
    if not inspect.isclass(obj) and sig.return_annotation not in (
            None, "None"):
        assert doc["Returns"] or doc["Yields"], f"{name}: no Returns"
    if name in RAISE_NOTHING:
        assert not doc["Raises"], f"{name}: documents Raises; take it " \
            f"out of RAISE_NOTHING"
    else:
        assert doc["Raises"], f"{name}: no Raises"
    assert "".join(doc["Examples"]).strip(), f"{name}: no Examples"


@pytest.mark.parametrize("name,obj", PUBLIC, ids=IDS)
def test_examples_run(name, obj, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("MPLBACKEND", "agg")
    finder = doctest.DocTestFinder(recurse=False)
    tests = [t for t in finder.find(obj, name, globs={"masndo": masndo})
             if t.examples]
    assert tests, f"{name}: its docstring has no doctest example"
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS |
                                   doctest.NORMALIZE_WHITESPACE)
    for t in tests:
        runner.run(t, out=lambda s: print(s, end=""))
    result = runner.summarize(verbose=False)
    assert result.failed == 0, f"{name}: {result.failed} example(s) failed"
    assert os.getcwd() == str(tmp_path)
