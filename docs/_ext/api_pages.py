"""The API reference's module pages, written from each module's ``__all__``.

`write` runs from ``conf.py`` before autosummary scans the sources, so a
name added to a module's ``__all__`` gets its page and one removed loses
it: the reference lists what the package exports, from one place.  A
name exported by several of the modules (``masndo.Protocol`` is
``masndo.protocols.Protocol``) is documented once, on the page of the
module it is defined under, and linked from the others.
"""

import importlib
from pathlib import Path

import masndo


#: the public modules, in the reference's order
MODULES = masndo.PUBLIC_MODULES


def home(obj, n, exporter):
    """The module of `MODULES` whose page documents `obj` (exported as
    `n`): the longest one that ``obj.__module__`` lies under and that
    exports it; `exporter` if none does."""
    where = getattr(obj, "__module__", None) or ""
    found = [name for name in MODULES
             if (where == name or where.startswith(name + "."))
             and n in getattr(importlib.import_module(name), "__all__", ())]
    return max(found, key=len) if found else exporter


def page(name):
    mod = importlib.import_module(name)
    own, elsewhere = [], []
    for n in sorted(mod.__all__, key=str.lower):
        obj = getattr(mod, n)
        where = home(obj, n, name) if callable(obj) else name
        (own if where == name else elsewhere).append((n, where))
    title = f"``{name}``"
    lines = [title, "=" * len(title), "", f".. automodule:: {name}",
             "   :no-members:", "", f".. currentmodule:: {name}", "",
             ".. autosummary::", "   :toctree: generated",
             ""]
    lines += [f"   {n}" for n, _ in own]
    if elsewhere:
        lines += ["", "Also exported here, documented with their modules:",
                  ""]
        lines += [f"- `{n} <{where}.{n}>`" for n, where in elsewhere]
    return "\n".join(lines) + "\n"


def write(folder):
    folder = Path(folder)
    folder.mkdir(exist_ok=True)
    for name in MODULES:
        path = folder / f"{name}.rst"
        text = page(name)
        if not path.exists() or path.read_text() != text:
            path.write_text(text)
