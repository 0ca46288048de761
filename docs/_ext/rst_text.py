"""Directives of this site that print reStructuredText they generate.

`parse_rst` parses it in the directive's page: a MyST (Markdown) page
parses text as Markdown, so there it is wrapped in an ``eval-rst`` block.
"""

from pathlib import Path


def parse_rst(directive, text):
    """The nodes of the reStructuredText `text`, for `directive`'s page."""
    env = directive.env
    if Path(env.doc2path(env.docname)).suffix == ".md":
        text = "```{eval-rst}\n" + text + "\n```"
    return directive.parse_text_to_nodes(text)
