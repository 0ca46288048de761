"""The documentation's code runs as written.

Every ```` ```python ```` and ```` ```pycon ```` block of a user-guide page
(and of the README and the site's front page) is run in order, in one fresh
interpreter per page and an empty folder: a ``python`` block as a script,
a ``pycon`` block as a doctest, whose outputs must be those the page shows.
The names a block defines are there for the next blocks of the same page,
as a reader typing them in one session has them.  Oracle: the outputs the
pages print (the doctests); a ``python`` block must run to its end.

Code that is not meant to run as it stands (a signature, an excerpt) is
written in a ``text`` block.  Run one page alone with

    python tests/test_doc_snippets.py docs/guide/graphs.md
"""

import doctest
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = [*sorted((ROOT / "docs" / "guide").glob("*.md")),
         ROOT / "docs" / "index.md", ROOT / "README.md"]
FENCE = re.compile(r"^```(python|pycon)[ \t]*\n(.*?)^```[ \t]*$",
                   re.MULTILINE | re.DOTALL)


def code_blocks(page):
    """``(kind, code, line)`` of each runnable block of `page`, in order."""
    text = Path(page).read_text()
    return [(m.group(1), m.group(2), text.count("\n", 0, m.start()) + 2)
            for m in FENCE.finditer(text)]


def run_page(page):
    """Run `page`'s blocks in one namespace; the number of failures."""
    page = Path(page)
    glob = {"__name__": "__main__"}
    parser = doctest.DocTestParser()
    runner = doctest.DocTestRunner(
        optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    for kind, code, line in code_blocks(page):
        where = f"{page.name}, line {line}"
        if kind == "python":
            exec(compile(code, where, "exec"), glob)
        else:
            test = parser.get_doctest(code, glob, where, str(page), line - 1)
            runner.run(test, clear_globs=False)
            glob.update(test.globs)
    return runner.failures


PAGES_WITH_CODE = [p for p in PAGES if code_blocks(p)]


def test_the_guide_has_code_to_run():
    names = {p.name for p in PAGES_WITH_CODE}
    assert {"loops.md", "fmus.md", "linearisation.md", "graphs.md",
            "README.md"} <= names


@pytest.mark.parametrize("page", PAGES_WITH_CODE,
                         ids=[p.name for p in PAGES_WITH_CODE])
def test_page_code_runs(page, tmp_path):
    env = {**os.environ, "MPLBACKEND": "Agg"}
    run = subprocess.run([sys.executable, __file__, str(page)],
                         cwd=tmp_path, env=env, capture_output=True,
                         text=True, timeout=600)
    assert run.returncode == 0, (
        f"{page.relative_to(ROOT)}: its code does not run as written\n"
        f"{run.stdout[-4000:]}\n{run.stderr[-4000:]}")


def test_a_wrong_output_fails(tmp_path):
    """The runner is not a formality: a page whose shown output is wrong,
    or whose script raises, fails."""
    wrong = tmp_path / "wrong.md"
    wrong.write_text("```python\nx = 2\n```\n\n```pycon\n>>> x + 1\n4\n```\n")
    assert run_page(wrong) == 1
    raises = tmp_path / "raises.md"
    raises.write_text("```python\nraise ValueError('no')\n```\n")
    with pytest.raises(ValueError):
        run_page(raises)


if __name__ == "__main__":
    sys.exit(1 if run_page(sys.argv[1]) else 0)
