"""The ``masndo`` parser for the CLI reference (``docs/cli.md``).

sphinx-argparse renders help texts as reStructuredText, where the
terminal's ``max |dy|`` would be a substitution and ``*`` emphasis;
`parser` is `masndo.cli.build_parser`'s parser with those characters
escaped in every description and help text, the texts otherwise as
``masndo --help`` prints them.
"""

import argparse

from masndo.cli import build_parser
from rst_text import escape


def _walk(parser):
    parser.description = escape(parser.description)
    parser.epilog = escape(parser.epilog)
    for action in parser._actions:
        if action.help not in (None, argparse.SUPPRESS):
            action.help = escape(action.help)
        if isinstance(action, argparse._SubParsersAction):
            for choice in action._choices_actions:
                choice.help = escape(choice.help)
            for sub in action.choices.values():
                _walk(sub)


def parser():
    p = build_parser()
    _walk(p)
    return p
