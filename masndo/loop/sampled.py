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
neighbour inputs (docs/communication.md).  Every sampled run counts the
messages (`SimulationResult.messages`).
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
from masndo.loop.communication import Communication, attach_channels

__all__ = ["CoSimulationPlant", "sampled_loop", "is_sampled_plant"]

_X0_TOL = 1e-12     # a discrete plant's initial x against the agent's x0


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
        state is the slave's `initial_state`).  Close it (or use it as a
        context manager) to release FMU plants.
    """
    h, substeps = _check_step(h, substeps)
    check_interconnect_memory(network)
    if communication is not None:
        if not isinstance(communication, Communication):
            raise SettingsError(
                f"`communication` must be a masndo.Communication (or None "
                f"for ideal messages), got {communication!r}")
        communication.check(network, h=h)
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
    loop.communication = communication
    loop.channels = channels        # what `message_counts` reads
    return loop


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
