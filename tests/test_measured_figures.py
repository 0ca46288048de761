"""The README's measured figures are those of the recorded run.

The documentation prints measured figures from the runs recorded in
``docs/measured/`` (``masndo bench --record``; `docs/_ext/measured.py`).
The README holds a copy of its block, since GitHub shows it without
Sphinx; this fails when the copy is not what the record gives, so a new
run cannot leave the README stale (``python docs/_ext/measured.py
--write-readme`` rewrites it).  Oracle: the record itself, re-read here.
"""

import json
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
