"""Closed-loop performance metrics, component by component.

Definitions (as the paper's figures read):

- ``tracking_error_max_after``: max |e_il(t)| over agents i, components l
  and t >= t_after;
- ``consensus_error_max_after``: the same for z^1 (the protocol's own
  consensus error: for ``leader_observer`` the local error x1 - yhat);
- `output_disagreement`: max |y_i - y_j| over agent pairs, components and
  t >= t_after (protocol-independent; not in `METRIC_KEYS`);
- ``settling_time_1pct``: the earliest output time after which every
  |e_il| stays within 0.01 (``None`` if it never settles);
- ``u_max_after``: max |u_ik(t)| for t >= t_after;
- ``ndo_error_rms_after``: RMS of D - Dhat over agents, levels, components
  and t >= t_after.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
import numpy.typing as npt

from masndo.errors import SettingsError
__all__ = ["compute_metrics", "accumulators", "accumulate",
           "output_disagreement", "METRIC_KEYS", "SETTLING_BAND"]

METRIC_KEYS = ("tracking_error_max_after", "consensus_error_max_after",
               "settling_time_1pct", "u_max_after", "ndo_error_rms_after")

#: The band of ``settling_time_1pct``.
SETTLING_BAND = 0.01


def _window(t, t_after):
    """The mask of the output times `t` at or after `t_after` (the window
    of the ``*_after`` metrics); refused if it is empty."""
    t = np.asarray(t)
    after = t >= t_after
    if not after.any():
        raise SettingsError(f"`t_after` = {t_after} is beyond the horizon "
                            f"t_end = {t[-1]}; choose t_after < t_end")
    return after


def compute_metrics(t: npt.ArrayLike,
                    signals: Callable[[str, str], npt.NDArray[np.float64]],
                    agents: Sequence[tuple[str, int]],
                    t_after: float = 3.0) -> dict[str, float | None]:
    """Metrics of one run.

    The definitions are those of `masndo.loop.metrics`
    (`SimulationResult.metrics` computes them for a run).

    Parameters
    ----------
    t : array_like (K,)
        Output times, increasing.
    signals : callable
        ``signals(agent, base) -> array (components, K)`` for ``base`` in
        ``e``, ``z1``, ``u``, ``D{q}``, ``Dhat{q}`` (q = 1..n), such as
        `SimulationResult.agent_signal`.
    agents : sequence of (str, int)
        Agent names and orders n.
    t_after : float
        Start of the window of the ``*_after`` metrics (s).

    Returns
    -------
    dict
        ``tracking_error_max_after``, ``consensus_error_max_after``,
        ``settling_time_1pct`` (None if the run never settles),
        ``u_max_after``, ``ndo_error_rms_after`` (the `METRIC_KEYS`) and
        ``t_after``.

    Raises
    ------
    SettingsError
        If no output time is at or after `t_after`.

    Examples
    --------
    One agent of order 1 whose error decays as ``exp(-5 t)``, every other
    signal zero:

    >>> import numpy as np
    >>> t = np.linspace(0.0, 1.0, 11)
    >>> def signals(agent, base):
    ...     if base == "e":
    ...         return np.exp(-5 * t)[None]     # one component
    ...     return np.zeros((1, t.size))
    >>> m = masndo.compute_metrics(t, signals, [("A1", 1)], t_after=0.5)
    >>> print(f"{m['tracking_error_max_after']:.3g}")
    0.0821
    >>> m["settling_time_1pct"], m["u_max_after"]
    (1.0, 0.0)
    >>> masndo.compute_metrics(t, signals, [("A1", 1)], t_after=2.0)
    Traceback (most recent call last):
    ...
    masndo.errors.SettingsError: `t_after` = 2.0 is beyond the horizon ...
    """
    after = _window(t, t_after)
    t = np.asarray(t)
    e = np.vstack([signals(a, "e") for a, _ in agents])
    z = np.vstack([signals(a, "z1") for a, _ in agents])
    u = np.vstack([signals(a, "u") for a, _ in agents])
    err = np.vstack([signals(a, f"D{q}") - signals(a, f"Dhat{q}")
                     for a, n in agents for q in range(1, n + 1)])
    outside = np.any(np.abs(e) > SETTLING_BAND, axis=0)
    if outside[-1]:
        settle = None
    elif not outside.any():
        settle = float(t[0])
    else:
        settle = float(t[np.flatnonzero(outside)[-1] + 1])
    return {
        "tracking_error_max_after": float(np.abs(e[:, after]).max()),
        "consensus_error_max_after": float(np.abs(z[:, after]).max()),
        "settling_time_1pct": settle,
        "u_max_after": float(np.abs(u[:, after]).max()),
        "ndo_error_rms_after": float(np.sqrt(np.mean(err[:, after] ** 2))),
        "t_after": float(t_after),
    }


#: The per-agent accumulators of `accumulate` (and of the compiled
#: integrator's reduction, `masndo.fast.compiled`), in its order.
ACCUMULATORS = ("e_max", "z_max", "u_max", "sq", "count", "last_out")


def accumulators(N):
    """Zeroed per-agent accumulators of `accumulate` for `N` agents: a
    dict of arrays (N,), `ACCUMULATORS`: ``e_max``, ``z_max``, ``u_max``,
    ``sq``, ``count`` and ``last_out`` (int64, -1)."""
    acc = {k: np.zeros(N) for k in ACCUMULATORS[:-1]}
    acc["last_out"] = np.full(N, -1, dtype=np.int64)
    return acc


def accumulate(Y, rows, ks, after, acc):
    """Add output times of a run to its per-agent accumulators (those of
    `masndo.fast.batch.metrics_from_accumulators`, which turns them into
    `compute_metrics`' values), vectorised over the agents.

    Parameters
    ----------
    Y : array (outputs, T)
        The run's outputs at T of its output times.
    rows : dict of int array (N, k)
        For ``e``, ``z1``, ``u``, ``D`` and ``Dhat``: each agent's rows of
        `Y` (`masndo.fast.compiled.metric_rows`; -1 where an agent has
        fewer components; ``D`` and ``Dhat`` paired column by column).
    ks : int array (T,)
        The indices of those times among the run's output times.
    after : bool array (T,)
        Which of them are in the window ``t >= t_after``.
    acc : dict of array (N,)
        `accumulators`, updated in place: ``e_max``, ``z_max``, ``u_max``
        (max over components and window times of |e|, |z1|, |u|; NaN
        wins), ``sq`` and ``count`` (the sum of (D - Dhat)^2 over the
        window and its number of terms), ``last_out`` (the last index in
        `ks` at which some |e_il| > `SETTLING_BAND`, over every time).
    """
    def magnitude(key, cols):           # |Y| per (agent, column, time)
        R = np.asarray(rows[key])
        valid = R >= 0
        A = np.abs(Y[np.where(valid, R, 0)][..., cols])
        A[~valid] = 0.0
        return A
    late = (magnitude("e", slice(None)) > SETTLING_BAND).any(axis=1)
    has = late.any(axis=1)
    last = np.asarray(ks)[late.shape[1] - 1 - np.argmax(late[:, ::-1],
                                                         axis=1)]
    acc["last_out"][has] = np.maximum(acc["last_out"][has], last[has])
    if not np.any(after):
        return acc
    for key, name in (("e", "e_max"), ("z1", "z_max"), ("u", "u_max")):
        np.maximum(acc[name], magnitude(key, after).max(axis=(1, 2)),
                   out=acc[name])
    D, Dh = np.asarray(rows["D"]), np.asarray(rows["Dhat"])
    valid = D >= 0
    err = Y[np.where(valid, D, 0)][..., after] - \
        Y[np.where(valid, Dh, 0)][..., after]
    err[~valid] = 0.0
    acc["sq"] += np.sum(err ** 2, axis=(1, 2))
    acc["count"] += valid.sum(axis=1) * int(np.count_nonzero(after))
    return acc


def output_disagreement(t, e, t_after):
    """max |y_i - y_j| over agents i, j, components l and t >= t_after.

    Parameters
    ----------
    t : array (K,)
        Output times.
    e : array (N, m, K)
        The agents' tracking errors ``e_i = y_i - y_r`` (or their outputs
        y_i: the leader's y_r cancels in y_i - y_j).
    t_after : float
        Start of the window.

    Returns
    -------
    float
        ``max_{t >= t_after, l} (max_i e_il(t) - min_i e_il(t))``.
    """
    e = np.asarray(e, dtype=float)[..., _window(t, t_after)]
    return float((e.max(axis=0) - e.min(axis=0)).max())
