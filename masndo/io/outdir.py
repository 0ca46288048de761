"""Output directories written whole or not at all.

A command that writes a directory of results (`masndo.studies.reproduce`,
`masndo.studies.sample_study`) writes into a temporary directory beside it and
renames it into place at the end, so an interrupted or failed run leaves
nothing half-written.  It refuses an existing directory that holds anything
but an earlier output of the same command (recognised by a JSON file whose
``generator`` key names the command), which it replaces.
"""

import json
import os
import shutil
import tempfile

from masndo.errors import MasndoError

__all__ = ["OutputDirectoryError", "OutputDirectory"]


class OutputDirectoryError(MasndoError, ValueError):
    """``out_dir`` cannot be used (exists with other content)."""


class OutputDirectory:
    """The output directory of one command.

    Parameters
    ----------
    out_dir : str or path-like
    generator : str
        The command, e.g. ``"masndo reproduce"``; written as the
        ``generator`` key of `marker`.
    marker : str
        The JSON file (in the directory) that carries `generator`.
    """

    def __init__(self, out_dir, generator, marker):
        self.path = os.path.abspath(os.fspath(out_dir))
        self.generator, self.marker = generator, marker
        self.check()

    def is_ours(self, path=None):
        """True if `path` (default: the output directory) holds an earlier
        output of this command."""
        try:
            with open(os.path.join(path or self.path, self.marker)) as f:
                return json.load(f).get("generator") == self.generator
        except (OSError, ValueError, AttributeError):
            return False

    def check(self):
        """Raise `OutputDirectoryError` unless the directory may be
        written: absent, empty, or an earlier output of this command."""
        out = self.path
        if not os.path.exists(out):
            return
        if not os.path.isdir(out):
            raise OutputDirectoryError(
                f"`out_dir` {out!r} exists and is not a directory; give a "
                f"new directory path")
        if os.listdir(out) and not self.is_ours():
            raise OutputDirectoryError(
                f"`out_dir` {out!r} exists, is not empty and is not the "
                f"output of an earlier `{self.generator}`; refusing to "
                f"replace it.  Give a new directory or remove it first")

    def partial(self):
        """A new temporary directory beside the output directory."""
        parent = os.path.dirname(self.path)
        os.makedirs(parent, exist_ok=True)
        return tempfile.mkdtemp(
            prefix=f".{os.path.basename(self.path)}.partial-", dir=parent)

    def move_into_place(self, tmp):
        """Rename `tmp` to the output directory, replacing an earlier
        output of this command."""
        out = self.path
        self.check()
        old = None
        if os.path.isdir(out):
            if os.listdir(out):
                old = tempfile.mkdtemp(prefix=f".{os.path.basename(out)}.old-",
                                       dir=os.path.dirname(out))
                os.rmdir(old)
                os.rename(out, old)
            else:
                os.rmdir(out)
        os.rename(tmp, out)
        os.chmod(out, 0o755 & ~_umask())
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)


def _umask():
    mask = os.umask(0)
    os.umask(mask)
    return mask
