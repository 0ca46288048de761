"""What a wheel of masndo holds: every package of the source tree.

pyproject.toml lists the packages by hand (``[tool.setuptools] packages``,
with ``package-dir`` mapping ``masndo.blocks``, ``masndo.models`` and
``masndo.fmu`` to the top-level folders ``blocks/``, ``models/``,
``fmu/``); an editable install finds a package left off the list, a wheel
does not.  Oracle: the folders holding an ``__init__.py``.
"""

import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_every_package_folder_is_listed_in_pyproject():
    conf = tomllib.loads((ROOT / "pyproject.toml").read_text())
    tool = conf["tool"]["setuptools"]
    listed = set(tool["packages"])
    found = set()
    for pkg, folder in tool["package-dir"].items():
        base = ROOT / folder
        for init in base.rglob("__init__.py"):
            rel = init.parent.relative_to(base)
            found.add(".".join([pkg, *rel.parts]) if rel.parts else pkg)
    assert found == listed, {"not listed": sorted(found - listed),
                             "listed, no such package": sorted(listed - found)}
