"""One collector of the problems found in a user's input file.

A checker (`masndo.io.scenario`, `masndo.studies.sweeps.spec`, the
simulation settings of `masndo.loop.simulate.check_settings`, the graph of
`masndo.loop.graph.Topology`) adds every problem it finds to a `Problems`
and raises once, listing all of them.  This module sits below every layer
(it imports nothing of masndo but `masndo.errors`).  A
problem names where it is (a file's key path such as
``agents[2] (A3).C``, ``defaults.tau`` or ``graph.adjacency``), the rule,
what was found and, when there is one, the fix or the names the user may
have meant.  Every problem is written the same way::

    `<where>` <rule>; found <value>[; did you mean <name>?][; <fix>]

`is_number` is the one test of a number: a real int or float that is
finite (not a bool, not a string).  A number that is absent is "required
(a number)", not "must be a number".
"""

import datetime
import difflib
import math

import numpy as np

from masndo.errors import ScenarioError

__all__ = ["MISSING", "Found", "Problem", "Problems", "close_matches",
           "is_number", "show"]


class _Missing:
    """No value: the key is absent (`Problem` then prints no "found")."""

    def __repr__(self):
        return "MISSING"


#: The `found` of a problem about a key that is absent.
MISSING = _Missing()

_SHOW_CHARS = 160


class Found(str):
    """What was found, described in words (printed as is, not quoted):
    ``Found("a 5 x 5 array")``."""


def is_number(v):
    """True if `v` is a real int or float (numpy's too) that is finite;
    False for a bool, a string, None, inf and nan."""
    return (isinstance(v, (int, float, np.integer, np.floating))
            and not isinstance(v, (bool, np.bool_)) and math.isfinite(v))


def show(v):
    """`v` as the user wrote it in TOML (true/false, inf), shortened."""
    if isinstance(v, Found):
        return str(v)
    if isinstance(v, (bool, np.bool_)):
        text = "true" if v else "false"
    elif isinstance(v, (datetime.date, datetime.time)):
        text = v.isoformat()            # as TOML writes a date or time
    elif isinstance(v, list):
        text = "[" + ", ".join(show(e) for e in v) + "]"
    elif isinstance(v, dict):
        text = "{" + ", ".join(f"{k} = {show(e)}" for k, e in v.items()) + "}"
    elif isinstance(v, float) and not math.isfinite(v):
        text = str(v)
    else:
        text = repr(v)
    if len(text) > _SHOW_CHARS:
        text = text[:_SHOW_CHARS - 5] + " ...]" if text[0] == "[" \
            else text[:_SHOW_CHARS - 4] + " ..."
    return text


def _number_trouble(v, positive=False, nonnegative=False):
    """``(rule, fix)`` saying why `v` is not `is_number` (or, with
    `positive`, not > 0; with `nonnegative`, not >= 0), or None."""
    gt = " > 0" if positive else " >= 0" if nonnegative else ""
    if v is MISSING:
        return f"is required (a number{gt})", None
    if is_number(v):
        low = (positive and v <= 0) or (nonnegative and v < 0)
        return (f"must be a number{gt}", None) if low else None
    if isinstance(v, (bool, np.bool_)):
        return f"must be a number{gt}, not true/false", \
            "write the number itself"
    if isinstance(v, (int, float, np.integer, np.floating)):
        return f"must be finite{gt.replace(' ', ' and ', 1)}", \
            "give a finite number"
    if isinstance(v, str):
        try:
            float(v)
        except ValueError:
            return f"must be a number{gt}", None
        return (f"must be a number{gt}, not a string",
                f"write {v.strip()} without quotes")
    return f"must be a number{gt}", None


class Problem(str):
    """One problem, as its message (a `str`), with its parts as attributes:
    ``where`` (the key path, or None), ``rule``, ``found`` (`MISSING` when
    the key is absent), ``fix`` and ``suggestions`` (names the user may
    have meant)."""

    def __new__(cls, where, rule, found=MISSING, fix=None, suggestions=()):
        text = f"`{where}` {rule}" if where is not None else rule
        if found is not MISSING:
            text += f"; found {show(found)}"
        suggestions = list(suggestions)
        if suggestions:
            text += "; did you mean " + " or ".join(
                f"`{s}`" for s in suggestions) + "?"
        if fix:
            text += f"; {fix}"
        self = super().__new__(cls, text)
        self.where, self.rule, self.found = where, rule, found
        self.fix, self.suggestions = fix, suggestions
        return self


class Problems:
    """Collects `Problem`s and raises them once as `error`.

    Parameters
    ----------
    origin : str
        The file (or what stands for it), the first word of the message.
    error : type
        A `masndo.errors` class taking ``(problems, header=...)``;
        `ScenarioError` by default.
    what : str
        What the file is ("scenario", "sweep file"), for the header.

    A problem added twice (the same text) is kept once.
    """

    def __init__(self, origin="<input>", error=ScenarioError,
                 what="scenario"):
        self.origin, self.error, self.what = origin, error, what
        self.items = []
        self._seen = set()

    def __len__(self):
        return len(self.items)

    def __iter__(self):
        return iter(self.items)

    def add(self, where, rule, found=MISSING, fix=None, suggestions=()):
        """Add a problem (see `Problem`); returns None, so a checker can
        ``return p.add(...)`` for "no value"."""
        prob = where if isinstance(where, Problem) else \
            Problem(where, rule, found, fix, suggestions)
        if prob not in self._seen:
            self._seen.add(prob)
            self.items.append(prob)

    def extend(self, problems):
        """Add each of `problems` (strings or `Problem`s, e.g. a
        `masndo.errors` exception's ``problems``)."""
        for prob in problems:
            if isinstance(prob, Problem):
                self.add(prob, None)
            else:
                self.add(None, str(prob))

    def unknown(self, where, name, known, found=MISSING, what="key"):
        """`name` (at `where`) is not one of `known`: lists them and the
        close ones."""
        known = sorted(map(str, known))
        self.add(where, f"unknown {what} (known: {', '.join(known)})", found,
                 suggestions=close_matches(name, known))

    def choice(self, where, value, options, fix=None):
        """`value` must be one of `options`."""
        options = list(options)
        self.add(where, f"must be one of {options}", value, fix,
                 suggestions=close_matches(value, options)
                 if isinstance(value, str) else ())

    def number(self, where, v, positive=False, fix=None, nonnegative=False):
        """`v` as a float if `is_number` (and > 0 with `positive`, >= 0
        with `nonnegative`), else None with the problem added (the rule
        says what is wrong; `MISSING` is "is required")."""
        trouble = _number_trouble(v, positive, nonnegative)
        if trouble is None:
            return float(v)
        rule, why = trouble
        return self.add(where, rule, v, why or fix)

    def integer(self, where, v, minimum, fix=None):
        """`v` if an int (not a bool) >= `minimum`, else None with the
        problem added."""
        if isinstance(v, (int, np.integer)) and not isinstance(
                v, (bool, np.bool_)) and v >= minimum:
            return int(v)
        if v is MISSING:
            return self.add(where, f"is required (an integer >= {minimum})",
                            fix=fix)
        return self.add(where, f"must be an integer >= {minimum}", v, fix)

    def numbers(self, where, v):
        """True if `v` is a number or a (nested) list of numbers; every
        entry that is not adds a problem at its own index."""
        if isinstance(v, list):
            if not v:
                self.add(where, "must not be empty", v)
                return False
            ok = [self.numbers(f"{where}[{k}]", e) for k, e in enumerate(v)]
            return all(ok)
        return self.number(where, v) is not None

    def table(self, data, key, where=None, required=False):
        """``data[key]`` if a table ({} when absent or not a table, with
        the problem added)."""
        where = where or key
        v = data.get(key)
        if v is None:
            if required:
                self.add(where, "is required (a table)")
            return {}
        if not isinstance(v, dict):
            self.add(where, "must be a table", v)
            return {}
        return v

    def keys(self, table, where, known):
        """A problem for each key of `table` that is not in `known`."""
        for k in sorted(set(table) - set(known), key=str):
            self.unknown(f"{where}.{k}" if where else str(k), str(k), known,
                         table[k])

    def raise_if_any(self, header=None):
        """Raise `error` with every problem, if there is one."""
        if self.items:
            n = len(self.items)
            raise self.error(self.items, header=header or (
                f"{self.origin}: invalid {self.what} ({n} "
                f"problem{'s' if n > 1 else ''}):"))


def close_matches(name, known):
    """Up to three of `known` close to `name`: those equal to it but for
    case, then (for names of two characters or more) those one edit away
    (a character changed, added, removed or two swapped: ``xo`` ->
    ``x0``, which `difflib` alone misses in short names), then those
    `difflib` finds close."""
    if not isinstance(name, str):
        return []
    known = [str(k) for k in known]
    out = [k for k in known if k != name and k.lower() == name.lower()]
    if len(name) >= 2:
        out += [k for k in known if k not in out and k != name and
                len(k) >= 2 and _one_edit(name, k)]
    out += [k for k in difflib.get_close_matches(name, known, n=3,
                                                 cutoff=0.6)
            if k not in out and k != name]
    return out[:3]


def _one_edit(a, b):
    """True if `a` and `b` differ by one character changed, added or
    removed, or by two neighbouring characters swapped."""
    if abs(len(a) - len(b)) > 1 or a == b:
        return False
    if len(a) == len(b):
        diff = [i for i, (x, y) in enumerate(zip(a, b)) if x != y]
        return len(diff) == 1 or (
            len(diff) == 2 and diff[1] == diff[0] + 1 and
            a[diff[0]] == b[diff[1]] and a[diff[1]] == b[diff[0]])
    short, long_ = (a, b) if len(a) < len(b) else (b, a)
    return any(long_[:i] + long_[i + 1:] == short
               for i in range(len(long_)))
