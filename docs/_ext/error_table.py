"""The ``error-table`` directive: every error class and what to do.

One row per class of `masndo.errors` (its ``__all__``) and of the output
errors of `masndo.outputs`: the class, the builtins it also is (what a
caller may catch instead), and its docstring, which says when it is
raised and ends with what to do.  Written from the classes themselves, so
the page lists every error there is.
"""

import importlib
import inspect

from sphinx.util.docutils import SphinxDirective

from rst_text import parse_rst

#: (module, names; None: the module's __all__)
SOURCES = (("masndo.errors", None),
           ("masndo.outputs", ("OutputDirectoryError",
                               "OutputNotWritableError")))


def _builtins(cls):
    out = [b.__name__ for b in cls.__mro__[1:]
           if b.__module__ == "builtins"
           and b not in (object, BaseException, Exception)]
    return ", ".join(f"``{n}``" for n in out) or "-"


def _cell(text, indent):
    pad = " " * indent
    return ("\n" + pad).join(text.splitlines())


class ErrorTable(SphinxDirective):
    has_content = False

    def run(self):
        lines = [".. list-table::", "   :header-rows: 1",
                 "   :widths: 20 15 65", "",
                 "   * - class", "     - also a", "     - raised when, and "
                 "what to do"]
        for modname, names in SOURCES:
            mod = importlib.import_module(modname)
            for name in names or mod.__all__:
                cls = getattr(mod, name)
                doc = inspect.getdoc(cls) or ""
                lines += [f"   * - `{modname}.{name}`",
                          f"     - {_builtins(cls)}",
                          f"     - {_cell(doc, 7)}"]
        return parse_rst(self, "\n".join(lines))


def setup(app):
    app.add_directive("error-table", ErrorTable)
    return {"parallel_read_safe": True, "version": "1"}
