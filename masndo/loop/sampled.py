"""The networked loop in sampled form: discrete-time blocks at step h.

`sampled_loop` (also `Network.sampled_loop`) builds, from the same network
description as `Network.closed_loop`, the loop of discrete-time
python-control blocks of step h (``dt = h``), with the same block and signal
names, so `masndo.simulate` runs it and every result accessor works alike.
Agents exchange data at the samples ``t_k = k h``; every block holds its
inputs over ``[t_k, t_k + h)`` (zero-order hold).  Each block is
discretised by `masndo.blocks.discretize.discretize`:

- DSC filters (linear `StateSpace`): exact zero-order hold;
- consensus, monitor, laws, message, leader and disturbance sources (no
  states): the same output function at ``t_k``;
- NDOs, the native plant and a Model Exchange FMU plant (`FMUPlant`, through
  its update function): ``substeps`` classical RK4 steps (order 4) of
  ``h / substeps`` over each sample step;
- a Co-Simulation FMU plant is already discrete (one ``fmi2DoStep(t_k, h)``
  per sample, `masndo.fmu.FMUSlave`) and is used as it is.

Order.  Each block's step is exact or of order 4 in h for its held inputs,
but the zero-order hold between blocks (an input held at ``u(t_k)`` instead
of following ``u(t)``) is a first-order error: the sampled loop approaches
the continuous loop with global error O(h), whatever the blocks' method.

Asking for a plant.  ``plants={"A2": ...}`` (in `Network` or
`Network.with_plants`) takes, for a sampled loop:

- ``None``: the native plant (RK4);
- a path to an FMU: its Model Exchange interface, integrated by RK4 over
  each step (as `Network.closed_loop` uses it continuously);
- ``CoSimulationPlant(path, ...)``: its Co-Simulation interface, opened as
  an `FMUSlave` of step h for each sampled loop, its states started at the
  agent's ``x0`` (set as start values);
- an `FMUSlave` (or any discrete python-control system of ``dt = h`` with
  the plant's signal names), copied into the loop; its state starts at its
  ``initial_state()``, which must hold the agent's ``x0``;
- any continuous python-control system: RK4, as the native plant.

A `CoSimulationPlant` or a discrete plant cannot be used in the continuous
loop (`Network.closed_loop` refuses it).

Imperfect communication.  ``communication=Communication(...)``
(`masndo.loop.communication`) delays, loses, corrupts with noise or
event-triggers the messages between agents: sender and channel blocks of
step h are added between the senders' message signals and the receivers'
neighbour inputs (docs/guide/communication.md).  Every sampled run counts the
messages (`SimulationResult.messages`).

Engines.  `masndo.simulate` runs a sampled loop by its ``engine``
attribute (``loop.engine = "interconnect"`` before the run; "auto" as
built): on its blocks (``"interconnect"``) or compiled (``"fused"``:
`masndo.fast.compiled.sampled.CompiledSampledLoop`, the same samples as
generated numba code, for native plants with linear observer gains on a
fixed graph, with or without imperfect communication; anything else is
refused by name).
``engine="auto"`` (the default) runs it compiled where that applies and
the run has at least `COMPILED_FROM` agent-samples (agents times samples:
below, the first build of a structure's kernels costs more than the
blocks' run), on the blocks otherwise (`sampled_engine`).
"""

from dataclasses import dataclass, field, replace

import numpy as np
import control as ct

from masndo.blocks.discretize import discretize, _check_step
from masndo.blocks.external_plant import (
    disturbance_passthrough, plant_signals, signal_problems)
from masndo.blocks.signals import block_name
from masndo.errors import DimensionError, SettingsError
from masndo.loop.closed_loop import (
    ClosedLoop, check_interconnect_memory, close_blocks)
from masndo.loop.communication import attach_channels, checked_communication

__all__ = ["CoSimulationPlant", "sampled_loop", "is_sampled_plant",
           "sampled_engine", "ENGINES", "COMPILED_FROM"]

_X0_TOL = 1e-12     # a discrete plant's initial x against the agent's x0

#: The engines of `masndo.simulate` for a sampled loop (module docstring).
ENGINES = ("auto", "interconnect", "fused")

#: ``engine="auto"`` compiles a sampled run of this many agent-samples or
#: more (agents times samples; a 20 s run of the paper's 4 agents at
#: h = 1 ms is 80,004).
COMPILED_FROM = 40_000


@dataclass(frozen=True)
class CoSimulationPlant:
    """An FMI 2.0 or 3.0 Co-Simulation FMU to use as an agent's plant in a
    sampled loop: ``plants={"A2": CoSimulationPlant("plant.fmu")}``.

    Parameters
    ----------
    path : str or os.PathLike
        The ``.fmu`` file (it must offer Co-Simulation).
    start_values : dict, optional
        More start values (``{variable name: value}``), e.g. ``cs_step``
        of an FMU exported by `masndo.fmu.export_fmu`; the states
        ``x1[0] ..`` are set from the agent's ``x0`` unless given here.
    reset : {'auto', 'state', 'instantiate'}
        As `FMUSlave`.
    tempdir : str or os.PathLike, optional
        As `FMUSlave`.
    """

    path: object
    start_values: dict = field(default_factory=dict)
    reset: str = "auto"
    tempdir: object = None

    def open(self, model, x0, h, name):
        """The `FMUSlave` of step `h` named `name`, started at ``x0``
        (native order) for a plant of `model`."""
        from masndo.fmu.cosim_block import FMUSlave
        _, states, _, _ = plant_signals(model)
        start = {s: float(v) for s, v in zip(states, x0)}
        start.update(self.start_values or {})
        return FMUSlave(self.path, h, name, start_values=start,
                        reset=self.reset, tempdir=self.tempdir)


def is_sampled_plant(plant):
    """True if `plant` is one only a sampled loop can hold: a
    `CoSimulationPlant` or a discrete-time python-control system."""
    return isinstance(plant, CoSimulationPlant) or (
        isinstance(plant, ct.InputOutputSystem)
        and ct.isdtime(plant, strict=True))


def sampled_loop(network, h, substeps=1, communication=None):
    """The sampled closed loop of `network` at step `h`.

    Parameters
    ----------
    network : Network
    h : float
        The communication and sample step (s), > 0.
    substeps : int
        RK4 steps per sample step in the NDOs and the native and Model
        Exchange plants (>= 1).
    communication : Communication, optional
        Delays, losses, noise and event-triggered sending of the messages
        between agents (`masndo.loop.communication`); None or an ideal
        one: every message arrives at once (no block is added).

    Returns
    -------
    ClosedLoop
        Its `system` is discrete (``dt = h``) with the continuous loop's
        inputs, outputs and state names; `ClosedLoop.initial_state` is
        consistent as for the continuous loop (a Co-Simulation plant's
        state is the slave's `initial_state`).  Its ``engine`` (``"auto"``;
        set ``"interconnect"`` or ``"fused"`` to choose) is the engine
        `masndo.simulate` runs it on (module docstring).  Close it (or use
        it as a context manager) to release FMU plants.
    """
    h, substeps = _check_step(h, substeps)
    check_interconnect_memory(network)
    checked_communication(communication, network, h)
    discrete = {nm: ag.plant for nm, ag in zip(network.names, network.agents)
                if is_sampled_plant(ag.plant)}
    native = network
    if discrete:
        native = network.with_agents(
            [replace(ag, plant=None) if nm in discrete else ag
             for nm, ag in zip(network.names, network.agents)])
    blocks = native.blocks(sampled=True)
    try:
        init = {}
        for i, name in enumerate(network.names):
            if name in discrete:
                plant, x0 = _discrete_plant(discrete[name], network.agents[i],
                                            name, h)
                blocks[name]["plant"] = plant
                init[plant.name] = x0
                model = network.agents[i].model
                if not any(v.startswith("D") for v in plant.output_labels):
                    blocks[name]["compound"] = disturbance_passthrough(
                        model, block_name(name, "compound"))
        blocks["leader"] = discretize(blocks["leader"], h)
        for name in network.names:
            blocks[name] = {b: discretize(sys, h, substeps=substeps)
                            for b, sys in blocks[name].items()}
        channels = attach_channels(communication, network, blocks, h)
        loop = ClosedLoop(network, blocks, init, dt=h)
    except BaseException:
        close_blocks(blocks)
        raise
    loop.h, loop.substeps = h, substeps
    loop.engine = "auto"            # masndo.simulate's (`sampled_engine`)
    loop.communication = communication
    loop.channels = channels        # what `message_counts` reads
    return loop


def sampled_engine(loop, engine="auto", horizon=None, params=None):
    """The compiled sampled loop (a
    `masndo.fast.compiled.sampled.CompiledSampledLoop`) that runs `loop`
    (a sampled `ClosedLoop`) for `masndo.simulate`'s `engine`, or None to
    run its blocks.

    Parameters
    ----------
    loop : ClosedLoop
        Built by `sampled_loop` (its ``h``, ``substeps`` and
        ``communication``).
    engine : {'auto', 'interconnect', 'fused'}
        The loop's ``engine`` (module docstring).
    horizon : float, optional
        The run's horizon, for ``auto``'s `COMPILED_FROM` rule (None: no
        rule).
    params : dict, optional
        The run's python-control parameters.

    Raises
    ------
    SettingsError
        An unknown `engine`, or ``engine="fused"`` for a loop the compiled
        engine does not run (every reason named).
    """
    if engine not in ENGINES:
        raise SettingsError(f"the sampled loop's `engine` must be one of "
                            f"{list(ENGINES)}, got {engine!r}; e.g. "
                            f"loop.engine = 'interconnect'")
    if engine == "interconnect":
        return None
    network = getattr(loop, "network", None)
    if network is None or getattr(loop, "h", None) is None:
        if engine == "fused":
            raise SettingsError("engine 'fused' runs a sampled loop built "
                                "by Network.sampled_loop(h); this system "
                                "is not one (use 'interconnect')")
        return None
    from masndo.fast.compiled.sampled import (CompiledSampledLoop,
                                              unsupported)
    comm = getattr(loop, "communication", None)
    if engine == "auto":
        if horizon is not None and (horizon / loop.h + 1) * len(
                network.names) < COMPILED_FROM:
            return None
        if unsupported(network, comm):
            return None
    cached = getattr(loop, "_compiled", None)
    if cached is not None and cached.params == (dict(params) if params
                                                else None):
        return cached
    from masndo.errors import ProtocolError
    try:
        compiled = CompiledSampledLoop(network, loop.h, loop.substeps, comm,
                                       params=params)
    except ProtocolError:       # a protocol the printer cannot step
        if engine == "fused":
            raise
        return None
    loop._compiled = compiled
    return compiled


def _discrete_plant(source, agent, name, h):
    """Agent `name`'s plant block from a `CoSimulationPlant` or a discrete
    system, and its initial state."""
    model, x0 = agent.model, agent.x0
    sysname = block_name(name, "plant")
    if isinstance(source, CoSimulationPlant):
        sys = source.open(model, x0, h, sysname)
    else:
        if not np.isclose(source.dt, h, rtol=1e-9, atol=0.0):
            raise SettingsError(
                f"agent {name}'s plant {source.name} is discrete with dt = "
                f"{source.dt}, not the loop's step h = {h}; build it with "
                f"dt={h} or give CoSimulationPlant(path) to open it at the "
                f"loop's step")
        sys = source.copy(sysname)
    try:
        problems = signal_problems(sys, model)  # states may differ (CS)
        X0 = (np.asarray(sys.initial_state(), dtype=float)
              if hasattr(sys, "initial_state") else
              np.asarray(x0, dtype=float))
        if X0.shape != (sys.nstates,):
            problems.append(f"an initial state of shape {X0.shape}, not "
                            f"({sys.nstates},)")
        else:
            problems += _x0_problems(sys, X0, model, x0)
        if problems:
            raise DimensionError(
                [f"agent {name}'s plant {sysname}: {p}" for p in problems],
                header=None if len(problems) == 1 else
                f"agent {name}'s plant {sysname}: {len(problems)} problems")
    except BaseException:
        if hasattr(sys, "close"):
            sys.close()
        raise
    return sys, X0


def _x0_problems(sys, X0, model, x0):
    """The plant's initial outputs ``x^q`` against the agent's ``x0``."""
    _, states, _, _ = plant_signals(model)
    y0 = np.asarray(sys.output(0.0, X0, np.zeros(sys.ninputs)), dtype=float)
    labels = list(sys.output_labels)
    got = np.array([y0[labels.index(s)] if s in labels else np.nan
                    for s in states])
    if np.all(np.abs(got - np.asarray(x0)) <= _X0_TOL * (1 + np.abs(x0))):
        return []
    return [f"starts at x = {got.tolist()}, not the agent's x0 = "
            f"{np.asarray(x0).tolist()}; set the FMU's start values (or "
            f"give CoSimulationPlant(path), which sets them from x0)"]
