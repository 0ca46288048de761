"""The README's measured figures are those of the recorded run.

The documentation prints measured figures from the runs recorded in
``docs/measured/`` (``masndo bench --record``; `docs/_ext/measured.py`).
The README holds a copy of its block, since GitHub shows it without
Sphinx; this fails when the copy is not what the record gives, so a new
run cannot leave the README stale (``python docs/_ext/measured.py
--write-readme`` rewrites it).  Oracle: the record itself, re-read here.

The other pages print benchmark outputs recorded whole
(``docs/measured/*.out.json``): each one a page prints is recorded, each
record is printed, each names a script of the repository, and a record is
written only for a command that succeeded, without the machine's paths.
"""

import json
import re
import shlex
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def measured():
    pytest.importorskip("sphinx")       # the module defines a directive
    sys.path.insert(0, str(ROOT / "docs" / "_ext"))
    try:
        import measured as module
    finally:
        sys.path.pop(0)
    return module


def test_readme_block_is_the_recorded_runs(measured):
    readme = (ROOT / "README.md").read_text()
    data = measured.load("bench")
    assert measured.readme_with_block(readme, data) == readme, (
        "README.md's measured figures differ from docs/measured/bench.json:"
        " run `python docs/_ext/measured.py --write-readme`")


def test_figures_are_read_from_the_record(measured):
    data = json.loads((ROOT / "docs" / "measured" / "bench.json")
                      .read_text())
    f = measured.figures(data)
    p = data["results"]["paper"]
    assert f["bench_paper_speedup"] == \
        f"{p['plain']['wall'] / p['fused']['wall']:,.0f}x"
    rings = data["results"]["rings"]
    assert f["bench_ratio_1e5_1e4"] == \
        f"{rings['100000']['simulate'] / rings['10000']['simulate']:.1f}"
    assert data["command"] in f["bench_command"]


def _pages_outputs():
    """``{name: [pages]}`` of the recorded outputs the pages print."""
    used = {}
    for page in [*(ROOT / "docs").rglob("*.md")]:
        if "_build" in page.parts:
            continue
        for name in re.findall(r"^```\{measured-output\} (\S+)",
                               page.read_text(), re.MULTILINE):
            used.setdefault(name, []).append(page.name)
    return used


def test_every_printed_output_is_recorded_and_every_record_printed(measured):
    used = _pages_outputs()
    recorded = set(measured.recorded_outputs())
    assert set(used) - recorded == set(), "pages print outputs never recorded"
    assert recorded - set(used) == set(), "records no page prints"
    for name in recorded:
        data = measured.load_output(name)
        argv = shlex.split(data["command"])
        assert argv[0] == "python" and (ROOT / argv[1]).is_file(), \
            f"{name}: {data['command']} does not run a script of the repo"
        assert data["output"].strip() and data["machine"]["cpus"] >= 1
        assert str(ROOT) not in data["output"]


def test_record_output_keeps_a_run_and_refuses_a_failure(measured, tmp_path,
                                                         monkeypatch):
    monkeypatch.setattr(measured, "MEASURED", tmp_path)
    code = f"print('made in', {str(ROOT)!r})"
    assert measured.record_output("ok", [sys.executable, "-c", code]) == 0
    data = measured.load_output("ok")
    assert data["output"] == "made in <repo>\n"
    assert shlex.split(data["command"]) == ["python", "-c", code]
    assert measured.output_caption(data).startswith(
        f"Output of ``{data['command']}``, recorded {data['date']}")
    before = measured.output_path("ok").read_text()
    bad = [sys.executable, "-c", "print('half'); raise SystemExit(3)"]
    monkeypatch.setattr(measured, "output_path",
                        lambda name: tmp_path / "ok.out.json")
    assert measured.record_output("ok", bad) == 3
    assert (tmp_path / "ok.out.json").read_text() == before
