"""Many independent runs of one scenario as one fused system.

`simulate_batch(networks)` joins independent networks that share a leader
into one network (the disjoint union of their graphs: a block-diagonal
adjacency) and simulates it once on the fused path (`masndo.fast.fused`), so
the solver and the vectorised right-hand side serve every run together;
the metrics of each run (the keys of `masndo.loop.metrics`) are accumulated
over the output times without keeping the outputs.  Agents of run r are
named ``R<r>A<i>``.  scipy's step control bounds the RMS error over all
states, which would let one run's error be up to sqrt(R) times what the
same tolerance allows a run alone; `simulate_batch` therefore divides
`rtol` and `atol` by sqrt(R) (``per_run_tolerance=True``), so every run is
held to the tolerance it would have alone.

`monte_carlo(scenario, runs, seed, ...)` draws the networks: disturbance
amplitudes and phases, initial states and gains perturbed around the
scenario's.  `run_monte_carlo` runs the same draws as an ensemble
(`masndo.fast.compiled.ensemble`): every run integrated alone, with its
own step size and tolerance, on numba's threads, its numbers derived from
the draws on one loop of the scenario (no network built per run), so each
run's metrics are its network's alone and a failed run is reported on its
own; it falls back to `simulate_batch` where an ensemble does not apply.
"""

from __future__ import annotations

import copy
import time as _time
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt
import scipy.sparse as sps

from masndo.blocks import Sinusoid, SumOfSinusoids
from masndo.errors import SettingsError
from masndo.loop.metrics import METRIC_KEYS

if TYPE_CHECKING:
    from masndo.io.scenario import Scenario
    from masndo.loop.network import Network

__all__ = ["simulate_batch", "monte_carlo", "run_monte_carlo", "batch_params",
           "metrics_from_accumulators", "BatchResult"]


class BatchResult:
    """Per-run metrics of a batch.

    `simulate_batch`, `run_monte_carlo` and the ensembles
    (`masndo.fast.compiled.ensemble`) make it.  Each parameter is kept as
    the attribute of the same name (`status` and `errors` as lists, their
    defaults filled in).

    Parameters
    ----------
    metrics : list of dict
        One dict per run, with the `masndo.loop.metrics` keys (their
        values None for a run that failed).
    settings : dict
        Solver settings, wall time, right-hand-side evaluations.
    draws : list of dict or None, optional
        What `monte_carlo` drew for each run.
    status : sequence of str, optional
        Per run ``"done"`` or ``"failed"`` (default: every run done).
    errors : sequence of Exception or None, optional
        Per run the `masndo.errors.SimulationError` that stopped it (its
        message and ``time``: what the run alone raises), None if done
        (default: None for every run).
    final_states : array (runs, nstates), list of array, or None, optional
        Each run's state at its end (`masndo.fast.compiled.ensemble`;
        None for a fused batch).
    t_stop, nfev, steps : array (runs,) or None, optional
        Each run's end time, right-hand-side evaluations and steps (an
        ensemble's; None for a fused batch, whose runs share them).

    Examples
    --------
    >>> from masndo.fast.batch import BatchResult
    >>> res = BatchResult([{"u_max_after": 1.5}, {"u_max_after": None}],
    ...                   {"runs": 2}, status=["done", "failed"])
    >>> len(res), res.failed(), res.errors
    (2, [1], [None, None])
    >>> res.column("u_max_after")
    array([1.5, nan])
    """

    def __init__(self, metrics: list[dict[str, Any]],
                 settings: dict[str, Any],
                 draws: list[dict[str, Any]] | None = None,
                 status: Sequence[str] | None = None,
                 errors: Sequence[Exception | None] | None = None,
                 final_states: npt.NDArray[np.float64] |
                 Sequence[npt.NDArray[np.float64] | None] | None = None,
                 t_stop: npt.NDArray[np.float64] | None = None,
                 nfev: npt.NDArray[np.int64] | None = None,
                 steps: npt.NDArray[np.int64] | None = None) -> None:
        self.metrics, self.settings, self.draws = metrics, settings, draws
        R = len(metrics)
        self.status = list(status) if status is not None else ["done"] * R
        self.errors = list(errors) if errors is not None else [None] * R
        self.final_states = final_states
        self.t_stop, self.nfev, self.steps = t_stop, nfev, steps

    def __len__(self) -> int:
        return len(self.metrics)

    def column(self, key: str) -> npt.NDArray[np.float64]:
        """One metric over the runs, as an array (NaN where None)."""
        return np.array([np.nan if m[key] is None else m[key]
                         for m in self.metrics], dtype=float)

    def failed(self) -> list[int]:
        """The indices of the runs that failed."""
        return [r for r, st in enumerate(self.status) if st != "done"]

    @classmethod
    def join(cls, parts: Sequence[tuple[Sequence[int], BatchResult]],
             runs: int) -> BatchResult:
        """One result of `runs` runs from ``[(run indices, BatchResult)]``
        (ensembles of the structures of a set of runs); the settings are
        the first part's with the counts and times summed."""
        metrics: list[Any] = [None] * runs
        status: list[Any] = [None] * runs
        errors: list[Any] = [None] * runs
        arrays = {"t_stop": np.zeros(runs), "nfev": np.zeros(runs, int),
                  "steps": np.zeros(runs, int)}
        finals: list[Any] = [None] * runs
        settings = dict(parts[0][1].settings)
        settings["timing"] = dict(settings.get("timing", {}))
        for k, (idx, res) in enumerate(parts):
            for j, r in enumerate(idx):
                metrics[r], status[r] = res.metrics[j], res.status[j]
                errors[r] = res.errors[j]
                finals[r] = None if res.final_states is None else \
                    res.final_states[j]
                for key, arr in arrays.items():
                    got = getattr(res, key)
                    if got is not None:
                        arr[r] = got[j]
            if k:
                for key in ("elapsed_s", "rhs_evaluations", "steps",
                            "failed"):
                    if key in res.settings:
                        settings[key] = settings.get(key, 0) + \
                            res.settings[key]
                for key, v in res.settings.get("timing", {}).items():
                    settings["timing"][key] = \
                        settings["timing"].get(key, 0.0) + v
        settings["runs"] = runs
        settings["structures"] = len(parts)
        same = len({None if f is None else f.shape for f in finals}) == 1
        return cls(metrics, settings, parts[0][1].draws if len(parts) == 1
                   else None, status, errors,
                   np.stack(finals) if same and finals[0] is not None
                   else finals, **arrays)


def union_network(networks: Sequence[Network]) -> Network:
    """The disjoint union of `networks` (same leader, same protocol and
    NDO setting) as one `Network`; agents of run r named ``R<r>A<i>``."""
    from masndo.loop.network import Network
    if not networks:
        raise SettingsError("`networks` is empty; give at least one network")
    first = networks[0]
    problems = []
    for r, net in enumerate(networks):
        if net.protocol != first.protocol or net.use_ndo != first.use_ndo:
            problems.append(
                f"run {r}: protocol {net.protocol!r}, NDO "
                f"{'on' if net.use_ndo else 'off'}; run 0 has "
                f"{first.protocol!r}, NDO {'on' if first.use_ndo else 'off'}"
                f": every network of a batch must have the same protocol "
                f"and NDO setting")
        if net.leader != first.leader:
            problems.append(f"run {r}: every network of a batch must "
                            f"follow the same leader (run 0's)")
    problems += _schedule_problems(networks)
    if problems:
        raise SettingsError(problems, header="the networks cannot share a "
                            "batch (simulate them separately):")
    agents, names = [], []
    for r, net in enumerate(networks):
        agents += copy.copy(net.agents)
        names += [f"R{r}A{i + 1}" for i in range(net.topology.N)]
    schedule = getattr(first, "schedule", None)
    if schedule is None:
        A, h = _block_diagonal([net.topology for net in networks])
        return Network(A, agents, first.leader, pinning=h, names=names,
                       protocol=first.protocol_spec, use_ndo=first.use_ndo,
                       directed=any(net.topology.directed
                                    for net in networks))
    from masndo.loop.schedule import Schedule
    # every network has a schedule here (`_schedule_problems`)
    schedules: list[Any] = [net.schedule for net in networks]
    graphs = [_block_diagonal([s.graphs[k] for s in schedules])
              for k in range(len(schedule.graphs))]
    union = Schedule.from_graphs(
        schedule.times, [A for A, _ in graphs], pinning=[h for _, h in graphs],
        names=names, directed=schedule.directed, period=schedule.period,
        window=schedule.window)
    return Network(union, agents, first.leader, protocol=first.protocol_spec,
                   use_ndo=first.use_ndo)


def _block_diagonal(tops):
    """``(A, h)`` of the disjoint union of the `Topology` objects
    `tops`."""
    blocks = [sps.csr_array(top.A) if not top.sparse else top.A
              for top in tops]
    return (sps.csr_array(sps.block_diag(blocks, format="csr")),
            np.concatenate([np.asarray(top.h) for top in tops]))


def _schedule_problems(networks):
    """Why switching `networks` cannot share a batch: a batch switches
    every run at the same instants, so either no network switches or all
    have schedules with the same switch instants and period."""
    scheds = [getattr(net, "schedule", None) for net in networks]
    if all(s is None for s in scheds):
        return []
    first = scheds[0]

    def kind(s):
        return "a fixed graph" if s is None else "a switching graph"
    out = []
    for r, s in enumerate(scheds):
        if (s is None) != (first is None):
            out.append(f"run {r} has {kind(s)}, run 0 {kind(first)}: a "
                       f"batch switches every run at the same instants")
        elif (s.times, s.period, s.window, s.directed) != \
                (first.times, first.period, first.window, first.directed):
            out.append(f"run {r}: switch instants {list(s.times)} (period "
                       f"{s.period}) differ from run 0's {list(first.times)} "
                       f"(period {first.period}): a batch switches every run "
                       f"at the same instants")
    return out


def batch_params(networks: Sequence[Network],
                 params: Sequence[Mapping[str, npt.ArrayLike] | None]
                 ) -> dict[str, Any]:
    """One `params` dict for `simulate_batch(networks, params=...)` from
    one dict per run.

    Each name of run r is put under its per-run names, ``R<r>A<i>_<name>``
    (a bare name for every agent of run r that has it).

    Parameters
    ----------
    networks : sequence of Network
        The runs' networks, in the batch's order.
    params : sequence of mapping or None
        `params[r]`: python-control's names for network r alone
        (``C1``, ``A1_C1``, `masndo.protocols.params`); None for none.

    Returns
    -------
    dict
        ``{R<r>A<i>_<name>: value}`` for `simulate_batch`.

    Raises
    ------
    SettingsError
        Listing every name that no agent of its run has.

    Examples
    --------
    >>> import masndo
    >>> from masndo.fast.batch import batch_params, monte_carlo
    >>> nets, _ = monte_carlo(masndo.load_scenario("paper"), 2)
    >>> batch_params(nets, [{"C1": 30.0}, {"A2_C1": 40.0}])
    ... # doctest: +NORMALIZE_WHITESPACE
    {'R0A1_C1': 30.0, 'R0A2_C1': 30.0, 'R0A3_C1': 30.0, 'R0A4_C1': 30.0,
     'R1A2_C1': 40.0}
    """
    from masndo.protocols.params import check_params
    out, problems = {}, []
    for r, (net, given) in enumerate(zip(networks, params)):
        defs = [net.definition(i) for i in range(len(net.agents))]
        names = [list(d.gains()) + sorted(d.model.parameters) for d in defs]
        try:                     # unknown names, bare and per-agent both
            check_params(net.names, defs, given)
        except SettingsError as err:
            problems += [f"run {r}: {p}" for p in err.problems]
            continue
        for key, v in (given or {}).items():
            hits = []
            for i, (agent, have) in enumerate(zip(net.names, names)):
                if key in have:
                    hits.append((i, key))
                elif key.startswith(f"{agent}_") and \
                        key[len(agent) + 1:] in have:
                    hits.append((i, key[len(agent) + 1:]))
            if not hits:
                problems.append(f"run {r}: {key!r} is not a parameter of "
                                f"its loop")
            for i, name in hits:
                out[f"R{r}A{i + 1}_{name}"] = v
    if problems:
        raise SettingsError(problems, header="`params` of the batch's runs"
                            " (names as `masndo.protocols.params` gives "
                            "them for the run alone):")
    return out


def simulate_batch(networks: Sequence[Network], horizon: float = 20.0,
                   dt: float = 0.01, method: str = "RK45",
                   rtol: float = 1e-6, atol: float = 1e-8,
                   t_after: float = 3.0, X0: npt.ArrayLike | None = None,
                   U: npt.ArrayLike | None = None, max_state: float = 1e6,
                   max_steps: int | None = None, progress: bool = False,
                   draws: list[dict[str, Any]] | None = None,
                   per_run_tolerance: bool = True,
                   params: Mapping[str, npt.ArrayLike] | None = None
                   ) -> BatchResult:
    """Simulate independent runs together; returns a `BatchResult`.

    The networks are joined into one (agents of run r named
    ``R<r>A<i>``) and simulated once on the fused path
    (`masndo.fast.fused.FusedLoop`); each run's metrics are accumulated
    over the output times without keeping the outputs.

    Parameters
    ----------
    networks : sequence of Network
        The runs: the same leader, protocol and NDO setting, and either
        all on a fixed graph or all with schedules that switch at the
        same instants.
    horizon, dt, method, rtol, atol, t_after, max_state, max_steps, progress
        The simulation keywords of `masndo.loop.simulate.simulate`
        (checked by its `check_settings`).
    X0, U : array_like or None, optional
        Refused unless None (or, for `U`, zeros): each run starts from its
        network's initial state and has no inputs.
    draws : list of dict, optional
        Kept as the result's `draws` (what `monte_carlo` drew).
    per_run_tolerance : bool, optional
        If True (the default), the solver's `rtol` and `atol` are divided
        by sqrt(runs), so that each run's RMS error is held to the
        tolerance it would have alone (module docstring).
    params : mapping of str to array_like, optional
        Gains and model parameters by python-control's names
        (`masndo.protocols.params`): ``C1`` for every agent of every run,
        ``R<r>A<i>_C1`` for one agent of run r (`batch_params` makes them
        from one dict per run).

    Returns
    -------
    BatchResult
        The runs' metrics (a failure of the batch raises instead).

    Raises
    ------
    SettingsError
        If `X0` or a non-zero `U` is given, a setting is out of range,
        `networks` is empty or its networks cannot share a batch,
        `t_after` is beyond the horizon, a name of `params` is not a
        parameter of the batch's loop, or a network is off the fused path.
    ResourceError
        If the output times would be too many (`check_settings`).
    SimulationError
        If the batch's solver fails or a state exceeds `max_state`.

    Examples
    --------
    >>> import masndo
    >>> from masndo.fast.batch import monte_carlo, simulate_batch
    >>> nets, draws = monte_carlo(masndo.load_scenario("paper"), 2, seed=1)
    >>> res = simulate_batch(nets, horizon=0.1, t_after=0.05, draws=draws)
    >>> len(res), res.status, res.settings["engine"]
    (2, ['done', 'done'], 'fused batch')
    >>> [f"{v:.3g}" for v in res.column("tracking_error_max_after")]
    ['0.71', '0.749']
    """
    from masndo.fast.fused import FusedLoop
    from masndo.loop.simulate import check_settings, refuse_settings
    refuse_settings("simulate_batch", {"X0": X0, "U": U},
                    "each run starts from its own network's initial state "
                    "and has no inputs; change the networks' x0 or "
                    "disturbances, or simulate a run alone")
    s = check_settings(horizon=horizon, dt=dt, method=method, rtol=rtol,
                       atol=atol, t_after=t_after, max_state=max_state,
                       max_steps=max_steps, progress=progress)
    union = union_network(networks)
    if s["t_after"] > s["horizon"]:
        raise SettingsError(f"`t_after` = {t_after} is beyond the horizon "
                            f"{horizon}; choose t_after < horizon")
    fused = FusedLoop(union, params=params)
    sizes = [net.topology.N for net in networks]
    run_of = np.repeat(np.arange(len(networks)), sizes)
    scale = np.sqrt(len(networks)) if per_run_tolerance else 1.0
    t0 = _time.perf_counter()
    sol, calls, _ = fused.integrate(
        horizon, dt, method, rtol / scale, atol / scale, max_state=max_state,
        max_steps=max_steps, progress=progress,
        what="the batch (a run, or the solver; simulate the runs "
             "separately to find which)")
    metrics = _metrics(fused, sol, run_of, len(networks), t_after)
    from masndo.loop.schedule import switch_settings
    switches = switch_settings(fused.schedule, sol.t)
    settings = dict(horizon=horizon, dt=dt, method=method, rtol=rtol,
                    atol=atol, solver_rtol=rtol / scale,
                    solver_atol=atol / scale, engine="fused batch",
                    runs=len(networks),
                    elapsed_s=_time.perf_counter() - t0,
                    rhs_evaluations=calls, steps=sol.steps, **switches)
    return BatchResult(metrics, settings, draws)


def _metrics(fused, sol, run_of, runs, t_after, chunk=64):
    """`masndo.loop.metrics.compute_metrics` per run, accumulated over the
    output times from the loop's outputs (`chunk` times at a time, so the
    outputs of a large batch are never all held)."""
    from masndo.fast.compiled import metric_rows
    from masndo.loop.metrics import accumulate, accumulators
    t = sol.t
    if not np.any(t >= t_after):
        raise SettingsError(f"`t_after` = {t_after} is beyond the horizon "
                            f"{t[-1]}; choose t_after < horizon")
    rows = metric_rows(fused)
    acc = accumulators(fused.N)
    graph = getattr(sol, "segment", None)
    for k0 in range(0, len(t), chunk):
        ks = np.arange(k0, min(k0 + chunk, len(t)))
        Y = fused.outputs_at(t[ks], sol.y[:, ks],
                             None if graph is None else graph[ks])
        accumulate(Y, rows, ks, t[ks] >= t_after, acc)
    return metrics_from_accumulators(acc, run_of, runs, t, t_after)


def metrics_from_accumulators(acc: Mapping[str, npt.NDArray[Any]],
                              run_of: npt.ArrayLike, runs: int,
                              t: npt.ArrayLike, t_after: float
                              ) -> list[dict[str, Any]]:
    """The metrics of each run (`masndo.loop.metrics.compute_metrics`'s
    keys) from per-agent accumulators over the output times.

    Parameters
    ----------
    acc : dict of array (N,)
        Per agent: ``e_max``, ``z_max``, ``u_max`` (max over components
        and output times ``t >= t_after`` of ``|e|``, ``|z1|``, ``|u|``),
        ``sq`` (sum of (D - Dhat)^2 over those times), ``count`` (its
        number of terms) and ``last_out`` (int: the index of the last
        output time at which some ``|e_il|`` exceeds
        `masndo.loop.metrics.SETTLING_BAND`, -1 if none; over all times).
    run_of : array of int (N,)
        The run of each agent.
    runs : int
        The number of runs (every run has an agent).
    t : array (K,)
        The output times.
    t_after : float
        The start of the metrics' window (kept as ``t_after``).

    Returns
    -------
    list of dict
        One dict per run: `METRIC_KEYS` and ``t_after``.  A run's settling
        time is the output time after its last ``last_out`` (``t[0]`` if
        none, None if that is the last output time).

    Examples
    --------
    >>> import numpy as np
    >>> from masndo.fast.batch import metrics_from_accumulators
    >>> acc = {"e_max": np.array([0.1, 0.3]), "z_max": np.array([0.2, 0.1]),
    ...        "u_max": np.array([5.0, 4.0]), "sq": np.array([0.5, 0.3]),
    ...        "count": np.array([20, 20]), "last_out": np.array([2, -1])}
    >>> t = np.arange(11) / 10
    >>> m = metrics_from_accumulators(acc, [0, 1], 2, t, 0.5)
    >>> m[0]["tracking_error_max_after"], m[0]["settling_time_1pct"]
    (0.1, 0.3)
    >>> m[1]["settling_time_1pct"], m[1]["t_after"]
    (0.0, 0.5)
    >>> print(f"{m[0]['ndo_error_rms_after']:.3g}")
    0.158
    """
    t = np.asarray(t)
    run_of = np.asarray(run_of)
    out = []
    for r in range(runs):
        sel = run_of == r
        last = int(acc["last_out"][sel].max())
        settle = None if last == len(t) - 1 else \
            float(t[0]) if last < 0 else float(t[last + 1])
        out.append({
            "tracking_error_max_after": float(acc["e_max"][sel].max()),
            "consensus_error_max_after": float(acc["z_max"][sel].max()),
            "settling_time_1pct": settle,
            "u_max_after": float(acc["u_max"][sel].max()),
            "ndo_error_rms_after": float(np.sqrt(acc["sq"][sel].sum() /
                                                 acc["count"][sel].sum())),
            "t_after": float(t_after),
        })
    assert all(set(METRIC_KEYS) <= set(m) for m in out)
    return out


def monte_carlo(scenario: Scenario, runs: int, seed: int | None = 0,
                amplitude: float = 0.2, phase: float = np.pi,
                x0: float = 0.05, gain: float = 0.0
                ) -> tuple[list[Network], list[dict[str, Any]]]:
    """`runs` networks drawn around `scenario`'s, and what was drawn.

    Every disturbance term's amplitude is scaled by ``1 + amplitude *
    U(-1, 1)`` and its phase shifted by ``phase * U(-1, 1)``; every initial
    state moved by ``x0 * N(0, 1)``; every gain C^q scaled by ``1 + gain *
    U(-1, 1)`` (one factor per agent and level).  `run_monte_carlo` runs
    the same draws without building the networks.

    Parameters
    ----------
    scenario : Scenario
        The scenario whose network the draws perturb.
    runs : int
        The number of networks drawn.
    seed : int or None, optional
        The seed of the draws (`numpy.random.default_rng`); the same seed
        draws the same numbers.
    amplitude : float, optional
        The relative spread of the disturbance amplitudes.
    phase : float, optional
        The spread of the disturbance phases, in rad.
    x0 : float, optional
        The standard deviation of the initial states' offsets.
    gain : float, optional
        The relative spread of the gains C^q (0: unchanged).

    Returns
    -------
    (list of Network, list of dict)
        The networks, and per run what was drawn: ``run`` (its index),
        ``x0`` (per agent, the initial state's offsets) and ``gain``
        (the factors by the loop's parameter names,
        `masndo.protocols.params`: ``{"A1_C1": factor, ...}``; run r's
        ``C1`` of agent A1 is its scenario's times that factor).

    Raises
    ------
    DimensionError
        If a drawn network is refused: a disturbance term whose drawn
        amplitude or phase is not finite (`amplitude` or `phase` not
        finite), an initial state that is not finite (`x0` not finite),
        or a gain C^q not finite or not positive definite (`gain` not
        finite, or >= 1 so that a factor can be <= 0).
    ScenarioError
        If the scenario's `Network` cannot be built
        (``scenario.network``).
    ValueError
        If `seed` is negative.

    Examples
    --------
    >>> import masndo
    >>> from masndo.fast.batch import monte_carlo
    >>> nets, draws = monte_carlo(masndo.load_scenario("paper"), 3, seed=1,
    ...                           gain=0.1)
    >>> len(nets), nets[0].names, sorted(draws[0])
    (3, ['A1', 'A2', 'A3', 'A4'], ['gain', 'run', 'x0'])
    >>> print(f"{draws[0]['gain']['A1_C1']:.3g}")
    0.966
    """
    net = scenario.network
    drawn = _draw(net, runs, seed, amplitude, phase, x0, gain)
    return ([_drawn_network(net, per, amplitude, phase) for per in drawn],
            _draw_records(net, drawn))


def _draw(net, runs, seed, amplitude, phase, x0, gain):
    """The random numbers of `monte_carlo`, in its order (run by run, agent
    by agent: each disturbance term's amplitude and phase uniforms, term
    after term; the initial state's normals; the gains' uniforms): per
    run, per agent ``(u_amplitude (T,), u_phase (T,), dx, g)``, T the
    agent's disturbance terms over its levels and signals, ``dx`` the
    initial state's offsets, ``g`` the gain factors per level."""
    rng = np.random.default_rng(seed)
    counts = [sum(len(sig.terms) for level in ag.disturbance for sig in level)
              for ag in net.agents]
    out = []
    for _ in range(runs):
        per = []
        for ag, T in zip(net.agents, counts):
            # one array of uniforms is the same numbers as one call per
            # number: amplitude, phase, amplitude, phase, ...
            u = rng.uniform(-1, 1, size=2 * T)
            dx = x0 * rng.normal(size=ag.x0.size)
            g = 1 + gain * rng.uniform(-1, 1, size=len(ag.C))
            per.append((u[0::2], u[1::2], dx, g))
        out.append(per)
    return out


def _draw_records(net, drawn):
    """`monte_carlo`'s per-run dicts of what was drawn."""
    out = []
    for r, per in enumerate(drawn):
        rec = {"run": r, "x0": [], "gain": {}}
        for name, (_, _, dx, g) in zip(net.names, per):
            rec["x0"].append(dx.tolist())
            rec["gain"].update({f"{name}_C{q + 1}": float(gq)
                                for q, gq in enumerate(g)})
        out.append(rec)
    return out


def _drawn_network(net, per, amplitude, phase):
    """The `Network` of one run's draws `per` (`_draw`)."""
    import dataclasses
    from masndo.loop.network import Network
    agents = []
    for ag, (ua, up, dx, g) in zip(net.agents, per):
        ua, up = iter(ua.tolist()), iter(up.tolist())
        dist = [[SumOfSinusoids(
            [Sinusoid(t.amplitude * (1 + amplitude * next(ua)), t.frequency,
                      t.phase + phase * next(up))
             for t in sig.terms], sig.offset) for sig in level]
            for level in ag.disturbance]
        agents.append(dataclasses.replace(
            ag, x0=ag.x0 + dx, C=[c * gq for c, gq in zip(ag.C, g.tolist())],
            disturbance=dist))
    return Network(getattr(net, "schedule", None) or net.topology, agents,
                   net.leader, protocol=net.protocol, use_ndo=net.use_ndo)


def run_monte_carlo(scenario: Scenario, runs: int, seed: int | None = 0,
                    amplitude: float = 0.2, phase: float = np.pi,
                    x0: float = 0.05, gain: float = 0.0,
                    threads: int | None = None, **settings: Any
                    ) -> BatchResult:
    """`monte_carlo`'s runs, simulated as an ensemble; returns a
    `BatchResult` with the draws.

    The draws are `monte_carlo`'s (the same random numbers for the same
    seed; ``result.draws`` its dicts).  Each run is integrated alone with
    its own step size (`masndo.fast.compiled.ensemble`, on numba's
    threads), so its metrics are those of its network simulated alone
    (``FusedLoop(network).simulate``) and a run that fails is reported in
    ``result.status`` and ``result.errors`` while the others go on.  The
    runs' numbers are derived from the draws on one loop of the scenario
    (no network is built per run); the first run's are checked against its
    network's loop, and where they differ (a protocol whose gains are not
    the fields `monte_carlo` scales) every run's loop is built from its
    network.

    What the ensemble cannot run (a switching graph, a method other than
    RK45, numba absent) runs as one fused batch (`simulate_batch`)
    instead, ``settings["engine"]`` of the result saying which ran.

    Parameters
    ----------
    scenario : Scenario
        The scenario whose network the draws perturb (its
        ``[simulation]`` gives the default settings).
    runs, seed, amplitude, phase, x0, gain
        The draws, as `monte_carlo`'s.
    threads : int, optional
        numba's threads (default: the cores free,
        `masndo.fast.threads.kernel_threads`).
    **settings
        `masndo.simulate`'s keywords over the scenario's ``[simulation]``
        (horizon, dt, rtol, atol, t_after, max_state, max_steps) and
        ``params`` (gains and model parameters by python-control's names
        for the scenario's loop alone, `masndo.protocols.params`, set on
        each run's loop as ``FusedLoop(network, params=...)`` sets them).

    Returns
    -------
    BatchResult
        Each run's metrics and status (a failed run does not stop the
        others), with `monte_carlo`'s draws; for an ensemble also each
        run's final state, end time, evaluations and steps.

    Raises
    ------
    SettingsError
        Before any run: for a scenario with ``[sampling]`` or
        ``[communication]`` (the ensemble is the continuous loop's), a
        loop off the fused path (FMU plants, nonlinear observer gains), as
        `simulate_batch` refuses it, a name of ``params`` that is not a
        parameter of the loop, or a setting out of range.

    Examples
    --------
    >>> import masndo
    >>> from masndo.fast.batch import run_monte_carlo
    >>> res = run_monte_carlo(masndo.load_scenario("paper"), 2, seed=1,
    ...                       horizon=0.1, t_after=0.05)
    >>> res.status, res.settings["engine"], res.final_states.shape
    (['done', 'done'], 'fused ensemble', (2, 40))
    >>> [f"{v:.3g}" for v in res.column("tracking_error_max_after")]
    ['0.71', '0.749']
    """
    from masndo.fast.compiled import ensemble as _ens
    from masndo.fast.fused import FusedLoop
    kinds = [f"[{k}]" for k in ("sampling", "communication")
             if getattr(scenario, k, None)]
    if kinds:
        raise SettingsError(
            f"run_monte_carlo simulates the continuous loop, but the "
            f"scenario has a {' and a '.join(kinds)} table (a sampled "
            f"loop); remove the table to study the continuous loop, or "
            f"run the sampled draws one by one (`monte_carlo`'s networks)")
    net = scenario.network
    sim = {k: v for k, v in {**scenario.simulation, **settings}.items()
           if k != "progress"}
    params = sim.pop("params", None) or None
    t0 = _time.perf_counter()
    drawn = _draw(net, runs, seed, amplitude, phase, x0, gain)
    draws = _draw_records(net, drawn)
    t_draw = _time.perf_counter() - t0
    template = FusedLoop(net, params=params)
    if _ens.ensemble_problems(template) or sim.get("method",
                                                   "RK45") != "RK45":
        nets = [_drawn_network(net, per, amplitude, phase) for per in drawn]
        if params:
            params = batch_params(nets, [params] * len(nets))
        res = simulate_batch(nets, draws=draws, params=params, **sim)
        res.settings.setdefault("timing", {})["draw_s"] = t_draw
        return res
    ens = _ens.Ensemble(template)
    t1 = _time.perf_counter()
    args, X0s, timing = _drawn_runs(ens, net, drawn, amplitude, phase)
    t2 = _time.perf_counter()
    first = FusedLoop(_drawn_network(net, drawn[0], amplitude, phase),
                      params=params)
    derived = "draws"
    same = _same_run(args[0], X0s[0], first)
    timing["check_s"] = _time.perf_counter() - t2
    if not same:
        derived = "networks"
        loops = [first] + [FusedLoop(_drawn_network(net, per, amplitude,
                                                    phase), params=params)
                           for per in drawn[1:]]
        args = [_pack_run(f) for f in loops]
        X0s = np.stack([f.initial_state() for f in loops])
    t_prep = _time.perf_counter() - t1
    res = ens.simulate(args, X0s, threads=threads, draws=draws, **sim)
    res.settings["derived_from"] = derived
    res.settings["timing"].update(draw_s=t_draw, prepare_s=t_prep,
                                  **timing)
    return res


def _pack_run(fused):
    from masndo.fast.compiled import _pack
    return _pack(fused)


def _same_run(args, X0, fused):
    """Whether a run's derived arguments and initial state are those of
    its own loop `fused`, exactly."""
    ref = _pack_run(fused)

    def flat(a):
        out = []
        for v in a:
            out += flat(v) if isinstance(v, tuple) else [np.asarray(v)]
        return out
    mine, theirs = flat(args[1:]), flat(ref[1:])     # [0]: message scratch
    return len(mine) == len(theirs) and all(
        a.shape == b.shape and np.array_equal(a, b)
        for a, b in zip(mine, theirs)) and np.array_equal(
            X0, fused.initial_state())


def _drawn_runs(ens, net, drawn, amplitude, phase):
    """Each run's arguments and initial state, from its draws (`_draw`) on
    the ensemble's template loop: the disturbance terms' amplitudes and
    phases, the gains C^q's entries of the flat parameters scaled, the
    plants' initial states moved, then the consistent initial state
    (`FusedLoop.initial_state`) and the arguments
    (`masndo.fast.compiled._pack`) of the run's view."""
    from masndo.fast.compiled import _pack
    from masndo.protocols.base import parameter_entries
    fused = ens.fused
    R = len(drawn)
    # where each agent's draws go: its group, its column in the group, its
    # terms' (signal, term) cells, its C^q entries of P
    where = {}
    for k, g in enumerate(fused.groups):
        names = [name for name, _, _ in parameter_entries(
            fused.network.definition(g.index[0]))]
        for j, i in enumerate(g.index):
            ag = net.agents[i]
            cells = [(r, t) for r, sig in enumerate(
                s_ for lv in ag.disturbance for s_ in lv)
                for t in range(len(sig.terms))]
            cols = [[c for c, nm in enumerate(names) if nm == f"C{q + 1}"]
                    for q in range(len(ag.C))]
            where[i] = (k, j, np.array(cells, dtype=int).reshape(-1, 2),
                        cols)
    P = [np.repeat(g.P[None], R, axis=0) for g in fused.groups]
    amp = [np.repeat(g.d_amp[None], R, axis=0) for g in fused.groups]
    ph = [np.repeat(g.d_phase[None], R, axis=0) for g in fused.groups]
    x0 = [[None] * len(net.agents) for _ in range(R)]
    for i, ag in enumerate(net.agents):
        k, j, cells, cols = where[i]
        ua = np.array([per[i][0] for per in drawn])          # (R, T)
        up = np.array([per[i][1] for per in drawn])
        g_ = np.array([per[i][3] for per in drawn])          # (R, levels)
        rs, ts = cells[:, 0], cells[:, 1]
        amp[k][:, rs, ts, j] = fused.groups[k].d_amp[rs, ts, j] * (
            1 + amplitude * ua)
        ph[k][:, rs, ts, j] = fused.groups[k].d_phase[rs, ts, j] + \
            phase * up
        for q, c in enumerate(cols):
            P[k][:, j, c] = fused.groups[k].P[j, c] * g_[:, q:q + 1]
        for r, per in enumerate(drawn):
            x0[r][i] = ag.x0 + per[i][2]
    t0 = _time.perf_counter()
    X0s = ens.initial_states(x0, P, amp, ph)
    t1 = _time.perf_counter()
    args = [_pack(ens.run_view([p[r] for p in P], [a[r] for a in amp],
                               [p[r] for p in ph])) for r in range(R)]
    return args, X0s, {"initial_states_s": t1 - t0,
                       "arguments_s": _time.perf_counter() - t1}
