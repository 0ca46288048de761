"""Progress on stderr: the one reporter every long-running call uses.

`Progress` is a bar drawn by tqdm (on stderr, redrawn at most ten times a
second on a terminal and every `LOG_INTERVAL` seconds in a log, left on
screen when it closes); disabled, it draws and prints
nothing and costs a method call per update.  `say` prints one line, above
any bar that is being drawn.

    with Progress(total=20.0, desc="simulating", unit="s",
                  enabled=progress) as bar:
        bar.update_to(t)            # absolute position (simulated time)
        bar.set_postfix_str("2 failed")

    with Progress(total=len(runs), desc="runs", enabled=progress) as bar:
        bar.advance()               # one more done
        bar.say("A1: done")         # a line above the bar
"""

import sys

from tqdm import tqdm

__all__ = ["Progress", "say"]

#: Smallest interval between two redraws of a bar on a terminal, s.
MIN_INTERVAL = 0.1
#: The same where stderr is not a terminal (a log file, CI): each redraw
#: there is a new line of text, so fewer.
LOG_INTERVAL = 10.0


class Progress:
    """A progress bar of `total` units (`unit` names them), or nothing.

    Parameters
    ----------
    total : float
        The end of the bar (a count, or a horizon in seconds).
    desc : str
        Written before the bar.
    unit : str
        ``"run"``, ``"s"`` (simulated seconds), ...
    enabled : bool
        False: nothing is drawn or printed.
    initial : float
        Where the bar starts (runs already done).
    """

    def __init__(self, total, desc, unit="it", enabled=True, initial=0):
        self.enabled = bool(enabled)
        self._bar = None
        if self.enabled:
            fmt = None
            if unit == "s":         # simulated time, not a count
                fmt = ("{desc}: t = {n:.3f} / {total:g} s |{bar}| "
                       "{percentage:3.0f} % [{elapsed}]{postfix}")
            tty = getattr(sys.stderr, "isatty", lambda: False)()
            self._bar = tqdm(total=total, desc=desc, unit=unit,
                             initial=initial, file=sys.stderr,
                             mininterval=MIN_INTERVAL if tty
                             else LOG_INTERVAL, bar_format=fmt,
                             dynamic_ncols=True, leave=True)

    def update_to(self, n):
        """Move the bar to `n` (never backwards)."""
        if self._bar is not None and n > self._bar.n:
            self._bar.update(n - self._bar.n)

    def advance(self, k=1):
        """`k` more units done."""
        if self._bar is not None:
            self._bar.update(k)

    def set_postfix_str(self, text):
        """Text written after the bar (counts of failures, a rate)."""
        if self._bar is not None:
            self._bar.set_postfix_str(text, refresh=False)

    def say(self, msg):
        """Print `msg` on its own line, above the bar."""
        if self.enabled:
            tqdm.write(msg, file=sys.stderr)

    def close(self):
        if self._bar is not None:
            self._bar.close()
            self._bar = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


def say(enabled, msg):
    """Print `msg` as one line on stderr if `enabled` (above any bar)."""
    if enabled:
        tqdm.write(msg, file=sys.stderr)
