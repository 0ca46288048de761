"""A sweep's output folder: results written incrementally, never partly.

Layout of ``DIR``::

    sweep.json           what sweep this folder holds (its key, the runs)
    batches/<id>.json    the rows of one finished task, written whole
                         (temporary file, then rename)
    results.csv          every row so far, rewritten whole (temporary file,
                         then rename) as tasks finish; pandas reads it
    timeseries/<run>.npz each run's outputs, with --timeseries

The batch files are the record: re-running the sweep reads them, skips
the runs they hold and finishes the rest.  A folder holding another
sweep's results is refused.
"""

from __future__ import annotations

import csv
import json
import math
import os
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

from masndo.outputs import atomic_file, check_writable
from masndo.loop.metrics import METRIC_KEYS
from masndo.studies.sweeps.spec import SweepError

if TYPE_CHECKING:
    from masndo.studies.sweeps.spec import Sweep

__all__ = ["ResultStore", "COLUMNS", "read_results"]

#: the columns before the parameters; metrics follow the parameters
COLUMNS = ["run_id", "point", "draw", "status", "error", "engine",
           "elapsed_s", "batch"]


def _cell(v):
    if v is None:
        return ""
    if isinstance(v, float):
        return "nan" if math.isnan(v) else repr(v)      # round-trips
    if isinstance(v, (list, dict)):
        return json.dumps(v, sort_keys=True)
    return str(v)


class ResultStore:
    """The output folder of `sweep` (created if needed).

    The folder's layout is the module docstring's; the rows already in
    its ``batches/`` are read (`rows`), so a re-run skips their runs
    (`done`).

    Parameters
    ----------
    out : str or path-like
        The folder: new, empty, or holding this sweep's results.
    sweep : Sweep
        The sweep whose results it holds (``sweep.json`` records its
        `Sweep.key`).

    Attributes
    ----------
    out : Path
        The folder.
    sweep : Sweep
        The sweep.
    columns : list of str
        The columns of ``results.csv``: `COLUMNS`, ``param:<path>`` for
        each grid and zip path, ``drawn``, then the metrics.
    rows : dict
        ``{run id: row}`` of every recorded run.

    Raises
    ------
    SweepError
        If `out` is not a folder, holds another sweep's results (another
        `Sweep.key`), is a non-empty folder of something else, or one of
        its records is unreadable.
    OutputNotWritableError
        If `out` cannot be written.

    Examples
    --------
    >>> from masndo.studies.sweeps import ResultStore, parse_sweep
    >>> sweep = parse_sweep({"sweep": {"scenario": "paper"},
    ...                      "grid": {"params.C1": [20.0, 40.0]}})
    >>> store = ResultStore("out", sweep)
    >>> store.columns[:4], store.columns[8:10]
    (['run_id', 'point', 'draw', 'status'], ['param:params.C1', 'drawn'])
    >>> run = sweep.runs()[0]
    >>> store.add("task0", [{"run_id": run.run_id, "point": 0, "draw": 0,
    ...                      "status": "failed", "error": "a message",
    ...                      "params": run.params, "metrics": {}}])
    1
    >>> store.done() == {run.run_id}
    True
    >>> store.write_csv().name
    'results.csv'
    >>> len(ResultStore("out", sweep).rows)
    1
    """

    def __init__(self, out: str | os.PathLike[str], sweep: Sweep) -> None:
        self.out = Path(out)
        self.sweep = sweep
        self.params = sweep.parameter_names()
        self.columns = (COLUMNS + [f"param:{p}" for p in self.params] +
                        ["drawn"] + list(METRIC_KEYS))
        head = self.out / "sweep.json"
        if self.out.exists() and not self.out.is_dir():
            raise SweepError(f"--out {self.out}: not a folder; give a "
                             f"folder for the results")
        check_writable(self.out, what="--out")
        if head.exists():
            try:
                held = json.loads(head.read_text())
            except (OSError, ValueError) as exc:
                raise SweepError(f"{head}: unreadable ({exc}); delete the "
                                 f"folder or give another --out") from None
            if held.get("key") != sweep.key:
                raise SweepError(
                    f"{self.out} holds the results of another sweep (key "
                    f"{held.get('key')}, from {held.get('origin')}), not of "
                    f"{sweep.origin} (key {sweep.key}: its base scenario, "
                    f"simulation, grid, zip, random, seed, draws, engine or "
                    f"batch differ); give another --out or delete that "
                    f"folder")
        elif self.out.exists() and any(self.out.iterdir()):
            raise SweepError(f"{self.out} exists and is not a sweep's "
                             f"folder; give a new or empty --out")
        self.out.mkdir(parents=True, exist_ok=True)
        if not head.exists():               # first, so the folder is known
            with atomic_file(head) as fh:
                json.dump({"key": sweep.key, "origin": sweep.origin,
                           "scenario": sweep.scenario,
                           "runs": len(sweep.runs()),
                           "parameters": self.params}, fh, indent=2)
        (self.out / "batches").mkdir(exist_ok=True)
        self.rows: dict[str, dict[str, Any]] = {}
        for f in sorted((self.out / "batches").glob("*.json")):
            try:
                held = json.loads(f.read_text())
            except (OSError, ValueError) as exc:
                raise SweepError(f"{f}: unreadable ({exc}); delete that "
                                 f"file (its runs are run again) or give "
                                 f"another --out") from None
            for row in held:
                self.rows.setdefault(row["run_id"], row)

    def done(self) -> set[str]:
        """The run ids recorded (done or failed)."""
        return set(self.rows)

    def add(self, batch_id: str, rows: list[dict[str, Any]],
            timeseries: Mapping[str, Mapping[str, Any]] | None = None
            ) -> int:
        """Record one task's rows (and time series), whole; returns the
        number of rows new to the folder (those of runs not recorded
        yet)."""
        for run_id, arrays in (timeseries or {}).items():
            import numpy as np
            ts = self.out / "timeseries"
            ts.mkdir(exist_ok=True)
            with atomic_file(ts / f"{run_id}.npz", binary=True) as fh:
                np.savez(fh, **arrays)
        new = [r for r in rows if r["run_id"] not in self.rows]
        if not new:
            return 0
        name = self.out / "batches" / f"{batch_id}.json"
        if name.exists():                 # never over an earlier record
            import hashlib
            tag = hashlib.sha256("".join(r["run_id"] for r in new).encode())
            name = name.with_name(f"{batch_id}-{tag.hexdigest()[:8]}.json")
        with atomic_file(name) as fh:
            json.dump(new, fh)
        for r in new:
            self.rows[r["run_id"]] = r
        return len(new)

    def write_csv(self) -> Path:
        """``results.csv``: every row so far, in the sweep's run order."""
        if getattr(self, "_order", None) is None:
            self._order = {r.run_id: k for k, r in
                           enumerate(self.sweep.runs())}
        order = self._order
        rows = sorted(self.rows.values(),
                      key=lambda r: order.get(r["run_id"], len(order)))
        with atomic_file(self.out / "results.csv", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(self.columns)
            for r in rows:
                flat = {**r, **{f"param:{p}": v
                                for p, v in r.get("params", {}).items()},
                        **r.get("metrics", {})}
                w.writerow([_cell(flat.get(c)) for c in self.columns])
        return self.out / "results.csv"


def read_results(out: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """``results.csv`` of a sweep folder as a list of dicts (numbers as
    floats), without pandas.

    Parameters
    ----------
    out : str or path-like
        The sweep's output folder.

    Returns
    -------
    list of dict
        One dict per row, by column name: the parameters, the metrics,
        ``elapsed_s``, ``point`` and ``draw`` as floats (None where
        empty); the other cells as the strings of the file.

    Raises
    ------
    SweepError
        If the folder has no ``results.csv``.

    Examples
    --------
    >>> from masndo.studies.sweeps import (ResultStore, parse_sweep,
    ...                                    read_results)
    >>> sweep = parse_sweep({"sweep": {"scenario": "paper"},
    ...                      "grid": {"params.C1": [20.0, 40.0]}})
    >>> store = ResultStore("out", sweep)
    >>> run = sweep.runs()[1]
    >>> _ = store.add("task0", [{
    ...     "run_id": run.run_id, "point": run.point, "draw": 0,
    ...     "status": "done", "params": run.params,
    ...     "metrics": {"u_max_after": 12.5}}])
    >>> _ = store.write_csv()
    >>> row, = read_results("out")
    >>> row["status"], row["point"], row["param:params.C1"]
    ('done', 1.0, 40.0)
    >>> row["u_max_after"], row["tracking_error_max_after"]
    (12.5, None)
    >>> read_results("elsewhere")
    Traceback (most recent call last):
    ...
    masndo.studies.sweeps.spec.SweepError: elsewhere: no results.csv ...
    """
    path = Path(out) / "results.csv"
    if not path.exists():
        raise SweepError(f"{out}: no results.csv (not a sweep's folder, or "
                         f"no run has finished); run `masndo sweep` first")
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    for r in rows:
        for k, v in r.items():
            if k.startswith("param:") or k in METRIC_KEYS or k in (
                    "elapsed_s", "point", "draw"):
                try:
                    r[k] = float(v) if v != "" else None
                except ValueError:
                    pass
    return rows
