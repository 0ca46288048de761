"""Output files and folders written whole or not at all.

This module is the one place where masndo writes outputs atomically:

- `atomic_file` writes one file: a temporary file in the same folder,
  flushed and synced, then renamed over the target (``os.replace``), or,
  with ``keep_existing=True``, hard-linked into place so that the first
  complete writer wins (the compiled kernel cache).
- `OutputDirectory` writes one folder of results (`masndo.studies.reproduce`,
  `masndo.studies.sample_study`, `masndo.loop.simulate.SimulationResult.save`,
  ...): a temporary folder beside it, renamed into place at the end, so an
  interrupted or failed run leaves nothing half-written.  It refuses an
  existing folder that holds anything but an earlier output of the same
  generator (recognised by a JSON marker file whose ``generator`` key names
  it), which it replaces.
- `check_writable` refuses, before any computation, an output path that
  cannot be written (a read-only folder, a parent that is a regular file).

Files and folders get the mode the process umask gives (``0o666 & ~umask``
and ``0o777 & ~umask``), as ``open`` and ``mkdir`` would, never the 0600 /
0700 of ``tempfile.mkstemp`` / ``mkdtemp``.  The umask is read without
changing it (see `umask`).
"""

import contextlib
import json
import os
import shutil
import tempfile
import threading

from masndo.errors import InputFileError, MasndoError

__all__ = ["OutputDirectoryError", "OutputNotWritableError", "OutputDirectory",
           "atomic_file", "check_writable", "umask", "file_mode", "dir_mode"]


class OutputDirectoryError(MasndoError, ValueError):
    """An output path that cannot be used (exists with other content, is
    not a folder, or cannot be written).

    What to do: name a new or empty folder, or one the same command wrote
    before."""


class OutputNotWritableError(OutputDirectoryError, InputFileError):
    """An output path that cannot be written (read-only folder, missing
    permission, a parent that is a regular file).  Also an
    `masndo.errors.InputFileError` and so an `OSError`, the builtin it
    replaces; ``path`` is the output path, ``reason`` why.

    What to do: choose a folder you can write, or fix its permissions."""


# -- the umask ----------------------------------------------------------------

#: Serialises the fallback of `umask`.  ``os.umask`` can only be read by
#: setting it, and the umask belongs to the whole process: while it is set
#: to the temporary value, a file another thread creates gets that mask.
#: The lock keeps masndo's own readers from interleaving (which could leave
#: the temporary value in place); the temporary value is the restrictive
#: 0o077, so a file created by some other thread in that instant is at worst
#: too private, never too open.  The fallback is used only where
#: ``/proc/self/status`` has no ``Umask:`` line (not Linux, or Linux < 4.7).
_UMASK_LOCK = threading.Lock()


def umask():
    """The process umask, read without changing it.

    Returns
    -------
    int
        E.g. ``0o022``.

    Notes
    -----
    Parses the ``Umask:`` line of ``/proc/self/status``.  Only where that is
    unavailable does it fall back to setting and restoring ``os.umask``
    under a module-level lock (see ``_UMASK_LOCK`` for why that is a
    fallback only: it races with threads that create files meanwhile, such
    as Dask's worker threads).
    """
    try:
        with open("/proc/self/status", encoding="ascii",
                  errors="replace") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    with _UMASK_LOCK:
        mask = os.umask(0o077)
        os.umask(mask)
    return mask


def file_mode():
    """The mode a new file gets from the umask: ``0o666 & ~umask()``."""
    return 0o666 & ~umask()


def dir_mode():
    """The mode a new folder gets from the umask: ``0o777 & ~umask()``."""
    return 0o777 & ~umask()


# -- can it be written? -------------------------------------------------------

def check_writable(path, what="output"):
    """Raise unless something can be written at `path`.

    Parameters
    ----------
    path : str or path-like
        An output file or folder, existing or not.
    what : str
        How the message names `path` (e.g. ``"--out"``).

    Raises
    ------
    OutputNotWritableError
        (an `OutputDirectoryError` and an `OSError`) if the nearest existing
        ancestor of `path` is not a folder, or creating and removing a
        temporary entry in it fails (read-only file system, no permission).
        When `path` is an existing folder, the entry is tried inside it.

    Notes
    -----
    The trial entry is really created: permission bits alone do not tell
    (root ignores them; a read-only mount does not show in them).
    """
    given = os.fspath(path)
    path = os.path.abspath(given)
    if os.path.isdir(path):
        where = path
    else:
        where = os.path.dirname(path)
        while not os.path.lexists(where):
            where = os.path.dirname(where)
        if not os.path.isdir(where):
            kind = ("a regular file" if os.path.isfile(where)
                    else "a broken link" if os.path.islink(where)
                    else "not a folder")
            raise OutputNotWritableError(
                f"cannot write {what} {given!r}: {where!r} is {kind}, not a "
                f"folder, so nothing can be created below it; give a path "
                f"whose parents are folders (or remove {where!r})",
                path=given, reason=f"{where} is {kind}")
    _try_folder(where, given, what)


def _try_folder(where, given, what):
    """Create and remove a temporary file in the folder `where`."""
    try:
        fd, probe = tempfile.mkstemp(prefix=".masndo-probe-", dir=where)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise OutputNotWritableError(
            f"cannot write {what} {given!r}: creating a file in {where!r} "
            f"failed ({exc.strerror or exc}); give a path in a folder you "
            f"can write to, or make {where!r} writable",
            path=given, reason=exc.strerror or str(exc)) from None


# -- one file -----------------------------------------------------------------

@contextlib.contextmanager
def atomic_file(path, binary=False, *, keep_existing=False,
                encoding="utf-8", newline=None):
    """Write the file `path` whole or not at all.

    A context manager yielding a file object open on a temporary file in
    the folder of `path` (its ``name`` is the temporary path).  When the
    block ends normally the file is flushed, synced to disk and renamed
    over `path`; when it raises, the temporary file is removed and `path`
    is left as it was.

    Parameters
    ----------
    path : str or path-like
        The file; its folder must exist.
    binary : bool
        Open in binary mode (``"wb"``) rather than text mode (``"w"``).
    keep_existing : bool
        If True and `path` exists when the block ends, keep it and discard
        what was written (the first complete writer wins: the file is put
        in place by ``os.link``, which fails if `path` exists).  Where hard
        links are not supported the file replaces `path` instead.
    encoding, newline : str, optional
        For text mode, as in `open`.

    Yields
    ------
    file object

    Notes
    -----
    The file gets the mode the umask gives (``0o666 & ~umask``).
    """
    mode = "wb" if binary else "w"
    path = os.path.abspath(os.fspath(path))
    folder, name = os.path.split(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{name}.", suffix=".part",
                               dir=folder)
    try:
        try:
            os.fchmod(fd, file_mode())
        except BaseException:
            os.close(fd)
            raise
        text = {} if binary else {"encoding": encoding, "newline": newline}
        # the file object takes over fd (and closes it, also if open fails)
        with open(tmp, mode, opener=lambda *_: fd, **text) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        _put_in_place(tmp, path, keep_existing)
    finally:
        with contextlib.suppress(OSError):
            os.unlink(tmp)


def _put_in_place(tmp, path, keep_existing):
    if keep_existing:
        try:
            os.link(tmp, path)
        except FileExistsError:
            return
        except OSError:                  # no hard links on this file system
            os.replace(tmp, path)
    else:
        os.replace(tmp, path)
    _sync_folder(os.path.dirname(path))


def _sync_folder(folder):
    """Make a rename in `folder` durable (best effort)."""
    with contextlib.suppress(OSError):
        fd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


# -- one folder ---------------------------------------------------------------

class OutputDirectory:
    """The output folder of one generator, written whole or not at all.

    Parameters
    ----------
    out_dir : str or path-like
    generator : str
        The command, e.g. ``"masndo reproduce"``; written (by the caller) as
        the ``generator`` key of `marker`.
    marker : str
        The JSON file (in the folder) that carries `generator`.
    what : str
        How messages name the folder (``"--out"`` on the command line).

    Raises
    ------
    OutputDirectoryError
        At once (before any computation) if `out_dir` cannot be written
        (see `check`).

    Examples
    --------
    >>> target = OutputDirectory(out, "masndo reproduce", "report.json")
    ... # doctest: +SKIP
    >>> with target.writing() as tmp:                     # doctest: +SKIP
    ...     write_everything_into(tmp)
    """

    def __init__(self, out_dir, generator, marker, what="`out_dir`"):
        self.path = os.path.abspath(os.fspath(out_dir))
        self.generator, self.marker, self.what = generator, marker, what
        self.check()

    def is_ours(self, path=None):
        """True if `path` (default: the output folder) holds an earlier
        output of this generator."""
        try:
            with open(os.path.join(path or self.path, self.marker)) as f:
                return json.load(f).get("generator") == self.generator
        except (OSError, ValueError, AttributeError):
            return False

    def check(self):
        """Raise `OutputDirectoryError` unless the folder may be written:
        absent, empty, or an earlier output of this generator, in a folder
        where entries can be created (`check_writable`)."""
        out = self.path
        if os.path.lexists(out) and not os.path.isdir(out):
            raise OutputDirectoryError(
                f"{self.what} {out!r} exists and is not a directory; give a "
                f"new directory path")
        if os.path.isdir(out) and os.listdir(out) and not self.is_ours():
            raise OutputDirectoryError(
                f"{self.what} {out!r} exists, is not empty and is not the "
                f"output of an earlier `{self.generator}` (no "
                f"{self.marker} naming it); refusing to replace it.  Give a "
                f"new directory or remove it first")
        # the temporary folder is created beside it and renamed over it
        if os.path.isdir(out):
            _try_folder(os.path.dirname(out), out, self.what)
        else:
            check_writable(out, what=self.what)

    def partial(self):
        """A new temporary folder beside the output folder (with the mode
        the umask gives)."""
        parent = os.path.dirname(self.path)
        os.makedirs(parent, exist_ok=True)
        tmp = tempfile.mkdtemp(
            prefix=f".{os.path.basename(self.path)}.partial-", dir=parent)
        os.chmod(tmp, dir_mode())
        return tmp

    def move_into_place(self, tmp):
        """Rename `tmp` to the output folder, replacing an earlier output
        of this generator."""
        out = self.path
        self.check()
        old = None
        os.chmod(tmp, dir_mode())
        if os.path.isdir(out):
            if os.listdir(out):
                old = tempfile.mkdtemp(prefix=f".{os.path.basename(out)}.old-",
                                       dir=os.path.dirname(out))
                os.rmdir(old)
                os.rename(out, old)
            else:
                os.rmdir(out)
        try:
            os.rename(tmp, out)
        except BaseException:
            if old is not None and not os.path.lexists(out):
                os.rename(old, out)         # put the earlier output back
            raise
        _sync_folder(os.path.dirname(out))
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)

    @contextlib.contextmanager
    def writing(self):
        """Yield a temporary folder (`partial`) to write the output into;
        move it into place when the block ends normally, remove it when
        the block raises."""
        tmp = self.partial()
        try:
            yield tmp
            self.move_into_place(tmp)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
