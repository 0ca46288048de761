"""The API reference's module pages, written from each module's ``__all__``.

`write` runs from ``conf.py`` before autosummary scans the sources, so a
name added to a module's ``__all__`` gets its page and one removed loses
it: the reference lists what the package exports, from one place.  A
name exported by several of the modules (``masndo.Protocol`` is
``masndo.protocols.Protocol``) is documented once, on the page of the
module it is defined under, and linked from the others.
"""

import functools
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


@functools.cache
def public_names():
    """Every name the reference documents: each public module and each
    name of its ``__all__``, under that module and under its home (read
    once per process: ``conf.py`` and `setup` both ask)."""
    names = set()
    for modname in MODULES:
        mod = importlib.import_module(modname)
        names.add(modname)
        for n in mod.__all__:
            names.add(f"{modname}.{n}")
            obj = getattr(mod, n)
            if callable(obj):
                names.add(f"{home(obj, n, modname)}.{n}")
    return frozenset(names)


_MISSING = object()


def lookup(full):
    """The object the dotted name `full` is (a module imported, then
    attributes), or `_MISSING`."""
    parts = full.split(".")
    for k in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:k]))
        except ImportError:
            continue
        break
    else:
        return _MISSING
    for part in parts[k:]:
        obj = getattr(obj, part, _MISSING)
        if obj is _MISSING:
            return _MISSING
    return obj


def short_classes(names):
    """``{short name: documented name}`` of the public classes
    (``Protocol``: ``masndo.protocols.Protocol``, its page's, `home`), for
    references that start with one (```Network.closed_loop```)."""
    out = {}
    for n in sorted(names):
        module, _, short = n.rpartition(".")
        obj = lookup(n)
        if isinstance(obj, type) and home(obj, short, module) == module:
            out[short] = n
    return out


def broken_public(target, names):
    """Why the unresolved reference `target` is an error, or None when it
    may stay text.  Only a dotted name under ``masndo`` is judged (a bare
    ```name``` is a parameter, ```numpy.load``` another project's): one
    that names a documented public object or a member of a public class,
    or that names nothing at all (a typo)."""
    if target.split(".")[0] != "masndo" or "." not in target:
        return None
    if lookup(target) is _MISSING:
        return "names nothing"
    owner, _, attr = target.rpartition(".")
    cls = lookup(owner)
    if target in names or (owner in names and isinstance(cls, type)
                           and attr in vars(cls)):
        return f"names {target}, which the reference documents,"
    return None                            # internal: stays text


def internal_inherited(names):
    """``{class's documented name: [member]}``: the public members a public
    class inherits from masndo's internal bases (``FMUPlant.close`` from
    ``masndo.fmu._support.FMUBlockLifecycle``), which no page documents
    otherwise; the class template documents them with the class's own.
    Members of public bases have their base's page; python-control's are
    python-control's."""
    public = {id(lookup(n)) for n in names}
    out = {}
    for n in names:
        cls = lookup(n)
        module, _, short = n.rpartition(".")
        if not isinstance(cls, type) or home(cls, short, module) != module:
            continue
        extra = set()
        for base in cls.__mro__[1:]:
            if id(base) in public or not base.__module__.startswith(
                    "masndo."):
                continue
            extra |= {k for k in vars(base) if not k.startswith("_")
                      and k not in vars(cls)}
        if extra:
            out[n] = sorted(extra)
    return out


def setup(app):
    """References to members of public classes by the class's short name
    (```Network.closed_loop```) resolve to the documented member; a
    reference that should resolve and does not is a warning, so ``-W``
    fails the build (`broken_public`); any other (a parameter written
    ```name```, an internal module) renders as text, as Sphinx does
    without ``nitpicky``."""
    from sphinx.util import logging
    logger = logging.getLogger("api_pages")
    names = public_names()
    classes = short_classes(names)

    def missing(app, env, node, contnode):
        if node.get("refdomain") != "py":
            return None
        target = node.get("reftarget", "").lstrip("~.")
        first, dot, rest = target.partition(".")
        if dot and first in classes:     # `Network.closed_loop`
            target = f"{classes[first]}.{rest}"
            found = env.get_domain("py").resolve_xref(
                env, node.get("refdoc", env.docname), app.builder,
                node.get("reftype", "obj"), target, node, contnode)
            if found is not None:
                return found
        why = broken_public(target, names)
        if why is not None:
            logger.warning(f"the reference `{node.get('reftarget')}` {why} "
                           f"but does not resolve: write its documented "
                           f"name", location=node, type="ref",
                           subtype="public")
        return None

    app.connect("missing-reference", missing)
    return {"parallel_read_safe": True, "version": "1"}
