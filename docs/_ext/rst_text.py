"""reStructuredText this site generates from the code's text.

`escape` makes plain text (a help text, a rule) literal in reST, where
``max |dy|`` would be a substitution and ``*`` emphasis.  `parse_rst`
parses generated reST in a directive's page: a MyST (Markdown) page
parses text as Markdown, so there it is wrapped in an ``eval-rst`` block.
"""

from pathlib import Path


def parse_rst(directive, text):
    """The nodes of the reStructuredText `text`, for `directive`'s page."""
    env = directive.env
    if Path(env.doc2path(env.docname)).suffix == ".md":
        text = "```{eval-rst}\n" + text + "\n```"
    return directive.parse_text_to_nodes(text)


def escape(text):
    """`text` with reST's inline markup characters made literal (None and
    other non-strings as they are)."""
    if not isinstance(text, str):
        return text
    return text.replace("\\", "\\\\").replace("|", "\\|").replace("*", "\\*")
