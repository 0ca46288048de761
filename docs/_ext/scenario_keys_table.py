"""The ``scenario-keys`` directive: every key of a scenario file.

Printed from `masndo.io.scenario_keys.KEYS`, the table the validator takes
its keys and defaults from, so the page and the validator cannot drift:
one table per section of the file, each key with its type, its default
and its rule.
"""

from sphinx.util.docutils import SphinxDirective

from rst_text import escape, parse_rst

from masndo.io.scenario_keys import KEYS, TABLES, Described, keys_of


def _toml(value):
    """A default as TOML writes it."""
    if isinstance(value, Described):
        return f"*{value.text}*"
    if isinstance(value, bool):
        return "``true``" if value else "``false``"
    if isinstance(value, str):
        return f'``"{value}"``'
    return f"``{value!r}``"


class ScenarioKeys(SphinxDirective):
    has_content = False

    def run(self):
        lines = []
        for table, what in TABLES.items():
            if table == "defaults":         # the agents' keys, listed
                lines += [f".. rubric:: {what}", ""]
                lines += ["Keys: " + ", ".join(f"``{name}``" for name in
                                               keys_of(table)), ""]
                continue
            keys = [k for k in KEYS if k.table == table]
            lines += [f".. rubric:: {what}", "",
                      ".. list-table::", "   :header-rows: 1",
                      "   :widths: 14 22 18 46", "",
                      "   * - key", "     - type", "     - default",
                      "     - rule"]
            for k in keys:
                lines += [f"   * - ``{k.name}``", f"     - {escape(k.type)}",
                          f"     - {_toml(k.default)}",
                          f"     - {escape(k.rule)}"]
            lines.append("")
        return parse_rst(self, "\n".join(lines))


def setup(app):
    app.add_directive("scenario-keys", ScenarioKeys)
    return {"parallel_read_safe": True, "version": "1"}
