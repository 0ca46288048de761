"""Export a controller or a whole closed loop as an FMI 2.0 FMU (ME + CS).

Both FMUs are "dx/dt = f(t, x, u; p), y = g(t, x, u; p)" systems run by the
generic runtime ``c/masndo_ode_fmu.c`` (interface ``c/masndo_ode.h``);
their ``ode.c`` is printed from the protocol's definition
(`masndo.fmu.protocol_codegen`): nothing of the controller is written by
hand.  Compiling, zipping, the GUID and `fmpy.validate_fmu` are those of
`masndo.fmu.export`.

`export_network_fmu` -- the whole closed loop of a `Network` (or
scenario): every plant and controller, the graph as constant CSR arrays
(weights a_ij, pinning h_i), the leader and the disturbances as
parameters.  It is the continuous loop: a scenario with ``[sampling]``
(which masndo runs sampled) is refused unless ``continuous=True`` says
the continuous loop is wanted (sample the FMU in the importing tool).
Variables (flat naming convention), in value-reference order:

inputs ``A1_d1[0]`` ...
    The closed loop's additive disturbance channels d^q_l (start 0), as
    the interconnect names them.
states ``A1_plant_x1[0]``, ``A1_ndo1_eta1[0]``, ``A1_filter1_abar1[0]`` ...
    Causality local, named as the interconnect's states
    (`masndo.blocks.signals`).  The plants' are initial exact (start x0).
    The controllers' are initial approx: at fmi2ExitInitializationMode
    the FMU computes them (``ode_initial``, printed from every
    `Block.initial`: eta(0) = Dhat0 - P(x(0)), a filter at its input
    alpha^q(0), evaluated in rounds as `ClosedLoop.initial_state` does)
    from the parameters, the plant states and the inputs as they are then,
    so gains, ``Dhat0`` and model parameters set before initialization
    give the loop of ``masndo.simulate(..., params=...)``; a controller
    state the importer set with fmi2SetReal keeps that value.  The
    modelDescription's start values are those at the export's
    parameters.  ``der(...)`` are their derivatives.
outputs ``A1_y[0]`` ... then ``yr[0]`` ...
    Per agent the layout of `Protocol.outputs` with the interconnect's
    labels, then the leader's y_r.
parameters ``A1_C1[0,0]``, ``A1_tau1[0]``, ``A1_L1[0,0]``, ``A1_p1[0]``, ``A1_Dhat01[0]``, ``A1_c``
    The gains (entry ``[r,c]`` of a matrix, ``[k]`` of a vector) and
    model parameters under the names of `masndo.protocols.params`
    (``<agent>_<name>``), in `parameter_entries` order per agent.  Every
    entry of a matrix gain is its own parameter, set individually: the
    FMU does not check that a gain masndo requires symmetric positive
    definite (C^q) is so -- set ``C1[0,1]`` and ``C1[1,0]`` together.
parameters ``A1_disturbance.d1[0].offset``, ``....amplitude[k]``, ``....frequency[k]``, ``....phase[k]``
    ``d^q_l(t) = offset + sum_k amplitude_k sin(frequency_k t + phase_k)``
    (k = 1, 2, ...; a cosine has phase pi/2).
parameters ``leader.yr[l].offset``, ``...amplitude[k]`` ...
    y_r the same way; dy_r and ddy_r are its exact derivatives.  The
    leader observer's exosystem state v0 (``leader_observer``) is computed
    from the same parameters, and its S (the frequencies, which terms have
    w = 0, which components have a constant state) is compiled into the
    agents' code: for such a network the frequencies, and the offset and
    w = 0 amplitudes of a component without a constant state, are
    constants (causality local, variability constant; not settable), the
    other leader parameters stay fixed parameters
    (docs/guide/defining-protocols.md, "The leader observer").
``cs_step``
    The Co-Simulation RK4 sub-step (s).

`export_controller_fmu` -- one agent's controller: inputs its plant's
states ``x1[0] ..``, each neighbour's messages ``A1__v[0]`` (one vector per
neighbour, in `Topology.neighbours` order; a message that is a plant state,
``x1``, is read from the neighbour's plant), the leader's signals it reads
(``yr[0]``, ``dyr[0]``; the leader observer's exosystem state
``v0[0]`` ...); states ``A2_ndo1_eta1[0]`` ...; outputs ``u[k]``,
its messages that are not plant states (``v[0]``), ``Dhat{q}``, ``z1``,
``e``, ``alpha{q}``, ``z{q}``; parameters the gains and model parameters
under their bare names (``C1[0,0]``, ``c``), the weights ``a_A1`` (a_ij of
each neighbour; the degree is their sum) and the pinning ``h``.  The start
values (states and inputs) are the agent's consistent initial point in its
network at the export's parameters; the states are initial approx and,
unless set, computed at fmi2ExitInitializationMode from the parameters
and the inputs (``ode_initial``, as for the network FMU).  Matrix gains
are set entry by entry, unchecked, as for the network FMU.  A scenario
with ``[sampling]`` is refused unless ``continuous=True``.  The leader
inputs are kept even for an unpinned agent (h is a parameter here),
unlike the interconnect's blocks.

Refused (one `FMUError` listing every problem): FMU or python-control
plants, nonlinear NDO gains (user callables), models with events.
"""

from __future__ import annotations

import html
import os
import tempfile
import xml.etree.ElementTree as ET
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np
import sympy as sp

from masndo.errors import FMUError
from masndo.fmu import export as _ex
from masndo.fmu.codegen import _c_comment, _c_string
from masndo.fmu.protocol_codegen import (
    agent_expressions, c_kernel, numeric_function)
from masndo.outputs import OutputDirectoryError, atomic_file, check_writable
from masndo.blocks.signals import (block_name, closed_loop_label,
                                   neighbour_signal, vec)
from masndo.protocols.base import LEADER_SIGNALS, parameter_entries

if TYPE_CHECKING:                                   # pragma: no cover
    import numpy.typing as npt

    from masndo.io.scenario import Scenario
    from masndo.loop.network import Network

__all__ = ["export_network_fmu", "export_controller_fmu",
           "network_fmu_problems", "RUNTIME_FILES"]

#: The generic runtime of these FMUs, copied to ``sources/``.
RUNTIME_FILES = ("masndo_ode_fmu.c", "masndo_ode.h", "fmi2Functions.h",
                 "fmi2FunctionTypes.h", "fmi2TypesPlatform.h")
SOURCE_FILES = ("ode.c", "masndo_ode_fmu.c")


# -- what can be exported ----------------------------------------------------

def _network(obj: Any, continuous: bool = False,
             option: str = "continuous=True") -> Network:
    """A `Network` from a Network or a `Scenario` (its ``network``); this
    package reads no scenario file itself (the command line does).  A
    scenario with ``[sampling]`` is refused unless `continuous` (the FMU
    is the continuous loop, which masndo does not run for that scenario);
    `option` is what the message calls that choice."""
    sampling = getattr(obj, "sampling", None)
    if sampling and not continuous:
        remove = ("from the scenario file" if option.startswith("--") else
                  "from the scenario (Scenario.with_options(step=False))")
        raise FMUError(
            f"the scenario has [sampling] step h = {sampling['step']:g} s "
            f"(substeps {sampling.get('substeps', 1)}): masndo runs it as "
            f"a sampled loop, but the FMU is the continuous loop; remove "
            f"[sampling] {remove}, or pass {option} to export the "
            f"continuous loop anyway (sample it in the importing tool)")
    net = getattr(obj, "network", obj)
    if all(hasattr(net, a) for a in ("topology", "agents", "definition",
                                     "protocol_spec")):
        return net
    raise FMUError(f"give a masndo Network or a Scenario "
                   f"(masndo.io.scenario.load_scenario), not {obj!r}")


def network_fmu_problems(network, agents=None):
    """Why agents of `network` cannot be exported (a list of str; empty if
    they can): FMU or python-control plants, nonlinear NDO gains, models
    with events, a switching topology.  `agents` (indices) restricts the
    check."""
    problems = []
    schedule = getattr(network, "schedule", None)
    if schedule is not None:
        problems.append(
            f"the network's graph switches (a schedule of "
            f"{len(schedule.graphs)} graphs, `graph.schedule`); these FMUs "
            f"hold one fixed graph and have no switch events: export a "
            f"network with a fixed graph (one `graph.adjacency`), or "
            f"simulate the switching network with masndo")
    for i in (range(network.topology.N) if agents is None else agents):
        name, ag = network.names[i], network.agents[i]
        if ag.plant is not None:
            problems.append(f"agent {name}: its plant is an FMU or a "
                            f"python-control system ({ag.plant!r}); the "
                            f"network FMU is generated from native models "
                            f"only: remove the plant swap")
        # a linear gain (masndo.blocks.LinearGain) has its L as a matrix
        bad = [q + 1 for q, g in enumerate(ag.ndo)
               if not hasattr(g, "L_matrix")]
        if network.use_ndo and bad:
            problems.append(f"agent {name}: the NDO gains of levels {bad} "
                            f"are nonlinear (user callables, not "
                            f"symbolic) and cannot be printed to C; use "
                            f"LinearGain (P = L x + p)")
        if ag.model.has_events:
            problems.append(f"agent {name}: model {ag.model.name!r} has "
                            f"events (sign, Abs, Min, Max or Piecewise); "
                            f"these FMUs have no event handling: use a "
                            f"model without events")
    return problems


def _refuse(network, agents=None, what="network"):
    problems = network_fmu_problems(network, agents)
    if problems:
        raise FMUError(problems, header=f"cannot export the {what} as an "
                       f"FMU:")


def _entry_name(name, idx):
    if name == "model":
        return idx
    if isinstance(idx, tuple):
        return f"{name}[{idx[0]},{idx[1]}]"
    return f"{name}[{idx}]"


def _sinusoid_params(prefix, sig):
    """[(name, value, description)] of a `SumOfSinusoids`."""
    out = [(f"{prefix}.offset", float(sig.offset), "constant term")]
    for t, (A, w, ph) in enumerate(sig._a, start=1):
        out += [(f"{prefix}.amplitude[{t}]", float(A), f"amplitude of term "
                 f"{t}"),
                (f"{prefix}.frequency[{t}]", float(w), f"frequency of term "
                 f"{t} (rad/s)"),
                (f"{prefix}.phase[{t}]", float(ph), f"phase of term {t} "
                 f"(rad)")]
    return out


# -- the consistent initial point ----------------------------------------------

class _Numeric:
    """Numeric messages and initial values of one definition."""

    def __init__(self, ex):
        self.msg = numeric_function(ex, ex.messages())
        self.init = numeric_function(ex, sp.Matrix.vstack(*ex.initial)
                                     if ex.initial else sp.zeros(0, 1))


def _leader_values(network, t):
    """The kernels' ``lead`` array at t: y_r, dy_r, ddy_r (3 m), then the
    exosystem state v0 if an agent reads it (`masndo.blocks.sources.
    exosystem_states`)."""
    m = network.m
    out = [c.derivative(t, k) for k in range(3) for c in network.leader[:m]]
    if network.reads_exosystem:
        from masndo.blocks.sources import exosystem_states
        out += [c(t) for c in exosystem_states(network.leader)]
    return np.array(out, dtype=float)


def _lead_size(sig, m, nlead):
    """The entries of leader signal `sig` in a ``lead`` array of `nlead`
    (m for y_r and its derivatives; the exosystem's v0 the rest)."""
    return nlead - 3 * m if sig == "v0" else m


def _exosystem_fill(network):
    """C lines filling ``lead[3 M + r]``, the exosystem state v0, from the
    leader's parameters ``leader.yr[l]...`` (`masndo.blocks.sources.
    exosystem_layout`: sin and cos of a term, a component's constant);
    none if no agent reads it.  The layout (which terms have w = 0) is the
    export's."""
    if not network.reads_exosystem:
        return ""
    from masndo.blocks.sources import exosystem_layout
    lines = []
    for r, (l, kind, j) in enumerate(exosystem_layout(network.leader)):
        def par(i):
            return f"p[lead_p[{l}] + {i}]"
        if kind == "const":          # the offset and the w = 0 terms
            expr = " + ".join([par(0)] + [
                f"{par(1 + 3 * k)} * sin({par(3 + 3 * k)})"
                for k, t in enumerate(network.leader[l].terms)
                if t.frequency == 0.0])
        else:
            fn = "sin" if kind == "sin" else "cos"
            expr = (f"{par(1 + 3 * j)} * {fn}({par(2 + 3 * j)} * t + "
                    f"{par(3 + 3 * j)})")
        lines.append(f"    lead[3 * M + {r}] = {expr};")
    return "\n".join(lines)


def _exosystem_constants(network):
    """The leader's parameters (`_sinusoid_params` names) the compiled
    exosystem depends on, when an agent reads it: every term's frequency
    (S and which terms have w = 0), and, for a component without a
    constant state (`masndo.blocks.sources.exosystem_layout`: offset and
    w = 0 terms all zero), its offset and its w = 0 terms' amplitudes (a
    non-zero value would need that state).  The network FMU declares them
    constants, which an importer cannot set.  Empty if no agent reads the
    exosystem."""
    if not network.reads_exosystem:
        return set()
    from masndo.blocks.sources import exosystem_layout
    has_const = {l for l, kind, _ in exosystem_layout(network.leader)
                 if kind == "const"}
    out = set()
    for l, sig in enumerate(network.leader):
        prefix = f"leader.yr[{l}]"
        for k, t in enumerate(sig.terms, start=1):
            out.add(f"{prefix}.frequency[{k}]")
            if l not in has_const and t.frequency == 0.0:
                out.add(f"{prefix}.amplitude[{k}]")
        if l not in has_const:
            out.add(f"{prefix}.offset")
    return out


def _dist_values(agent, t):
    return np.array([c(t) for lv in agent.disturbance for c in lv],
                    dtype=float)


def initial_point(network, t0=0.0, params=None):
    """``(xp, xc, msgs)`` per agent at t0: the plants at x0 and the
    controller states from their `Block.initial` expressions, evaluated in
    rounds (a filter starts at its input, which may read the level
    below), as `ClosedLoop.initial_state` does."""
    top = network.topology
    N = top.N
    exs = [agent_expressions(network.definition(i)) for i in range(N)]
    nums = {}
    for ex in exs:
        nums.setdefault(id(ex), _Numeric(ex))
    lead = _leader_values(network, t0)
    pv = [_flat(network, i, params) for i in range(N)]
    g = [np.array([float(sum(top.neighbours(i).values())),
                   float(top.h[i])]) for i in range(N)]
    dist = [_dist_values(network.agents[i], t0) for i in range(N)]
    xp = [np.asarray(network.agents[i].x0, dtype=float) for i in range(N)]
    xc = [np.zeros(ex.nxc) for ex in exs]
    rounds = _init_rounds(exs)
    index = {nm: i for i, nm in enumerate(network.names)}
    for _ in range(rounds):
        msgs = [nums[id(exs[i])].msg(xp[i], xc[i], np.zeros(exs[i].nmsg),
                                     lead, g[i], pv[i], dist[i])
                for i in range(N)]
        new = []
        for i in range(N):
            nbr = np.zeros(exs[i].nmsg)
            for nb, w in top.neighbours(i).items():
                nbr = nbr + w * msgs[index[nb]]
            new.append(nums[id(exs[i])].init(xp[i], xc[i], nbr, lead, g[i],
                                             pv[i], dist[i]))
        xc = new
    msgs = [nums[id(exs[i])].msg(xp[i], xc[i], np.zeros(exs[i].nmsg), lead,
                                 g[i], pv[i], dist[i]) for i in range(N)]
    return xp, xc, msgs


def _flat(network, i, params=None):
    from masndo.protocols.params import flat_values
    return flat_values(network.definition(i),
                       network.parameter_values(i, params))


# -- the network FMU -----------------------------------------------------------

def _message_layout_problems(network, exs):
    layouts = {tuple((n, s) for n, _, s in ex.msg_layout) for ex in exs}
    if len(layouts) > 1:
        return [f"the agents' messages differ in layout ({sorted(layouts)});"
                f" the network FMU needs one layout for every agent"]
    return []


def _network_spec(network, cs_step, params=None):
    top = network.topology
    N, m = top.N, network.m
    names = network.names
    _refuse(network)
    exs = [agent_expressions(network.definition(i)) for i in range(N)]
    problems = _message_layout_problems(network, exs)
    if problems:
        raise FMUError(problems, header="cannot export the network as an "
                       "FMU:")
    kinds = []                          # distinct AgentExpressions
    kind_of = []
    for ex in exs:
        for k, e in enumerate(kinds):
            if e is ex:
                kind_of.append(k)
                break
        else:
            kinds.append(ex)
            kind_of.append(len(kinds) - 1)
    xp0, xc0, _ = initial_point(network, params=params)
    V = _Vars()
    # inputs: the additive disturbance channels
    u_off = []
    for i, nm in enumerate(names):
        model = network.agents[i].model
        u_off.append(V.n("u"))
        for q in range(1, model.n + 1):
            for l in range(m):
                V.add("u", f"{nm}_d{q}[{l}]", 0.0,
                      f"agent {nm}: additive external disturbance "
                      f"d^{q}_{l} (enters dx^{q}_{l}/dt)")
    # states
    x_off = []
    for i, nm in enumerate(names):
        ex, model = exs[i], network.agents[i].model
        x_off.append(V.n("x"))
        for k, label in enumerate(_plant_state_labels(nm, model.n, m)):
            q, l = divmod(k, m)
            V.add("x", label, float(xp0[i][k]),
                  f"agent {nm}: plant state x^{q + 1}_{l}")
        for k, (label, blk, st) in enumerate(_controller_state_labels(nm,
                                                                      ex)):
            V.add("x", label, float(xc0[i][k]),
                  f"agent {nm}: state {st} of block {blk} (computed at "
                  f"fmi2ExitInitializationMode from the parameters and the "
                  f"plant states, unless set)", computed=True)
    # outputs
    y_off = []
    for i, nm in enumerate(names):
        model = network.agents[i].model
        y_off.append(V.n("y"))
        for label, sig, size in network.protocol_spec.outputs(
                model.n, model.m, model.s):
            for k, lab in enumerate(vec(label, size)):
                V.add("y", closed_loop_label(nm, lab), 0.0,
                      f"agent {nm}: signal {sig}[{k}]")
    for k, lab in enumerate(vec("yr", m)):
        V.add("y", lab, 0.0, f"the leader's output y_r[{k}]")
    # parameters: gains and model parameters per agent
    p_off = []
    for i, nm in enumerate(names):
        d = network.definition(i)
        p_off.append(V.n("p"))
        vals = _flat(network, i, params)
        for (name, idx, _), v in zip(parameter_entries(d), vals):
            what = "model parameter" if name == "model" else "gain"
            V.add("p", f"{nm}_{_entry_name(name, idx)}", float(v),
                  f"agent {nm}: {what} "
                  f"{idx if name == 'model' else name}")
    # disturbances and leader
    ch_terms, ch_p = [], []
    for i, nm in enumerate(names):
        ag = network.agents[i]
        for q, lv in enumerate(ag.disturbance, start=1):
            for l, sig in enumerate(lv):
                ch_p.append(V.n("p"))
                ch_terms.append(len(sig.terms))
                for name, v, desc in _sinusoid_params(
                        f"{nm}_disturbance.d{q}[{l}]", sig):
                    V.add("p", name, v, f"agent {nm}: disturbance d^{q}_{l}:"
                          f" {desc}")
    lead_terms, lead_p = [], []
    fixed = _exosystem_constants(network)
    for l, sig in enumerate(network.leader):
        lead_p.append(V.n("p"))
        lead_terms.append(len(sig.terms))
        for name, v, desc in _sinusoid_params(f"leader.yr[{l}]", sig):
            if name in fixed:
                desc += (" (constant: the agents' leader observers "
                         "compile the exosystem S)")
            V.add("p", name, v, f"the leader's y_r[{l}]: {desc}",
                  constant=name in fixed)

    # ModelStructure: what each derivative and output reads
    kind_reads = []
    for ex in kinds:
        model = ex.definition.model
        outs = network.protocol_spec.outputs(model.n, model.m, model.s)
        ymat = sp.Matrix.vstack(*[ex.signals[sig] for _, sig, _ in outs])
        kind_reads.append({"msg": ex.reads(ex.messages()),
                           "dx": ex.reads(ex.plant_rhs) +
                           ex.reads(ex.state_derivatives()),
                           "y": ex.reads(ymat)})
    nxp = [len(exs[i].arrays["xp"]) for i in range(N)]

    def known(i, arr, k):
        return {"xp": ("x", x_off[i] + k), "xc": ("x", x_off[i] + nxp[i] + k),
                "dist": ("u", u_off[i] + k)}.get(arr)

    msg_deps = [[{known(i, a, k) for a, k in row} - {None}
                 for row in kind_reads[kind_of[i]]["msg"]] for i in range(N)]
    for i in range(N):
        nbrs = [index for index in
                (names.index(nb) for nb in top.neighbours(i))]
        for part in ("dx", "y"):
            for row in kind_reads[kind_of[i]][part]:
                dep = set()
                for a, k in row:
                    if a == "nbr":
                        for j in nbrs:
                            dep |= msg_deps[j][k]
                    else:
                        dep.add(known(i, a, k))
                V.deps[part].append(dep - {None})
    V.deps["y"] += [set() for _ in range(m)]           # the leader's y_r

    # the C text
    out = [_ODE_HEADER.format(what=f"the closed loop of {N} agents "
                              f"(protocol {network.protocol_spec.name!r})")]
    for k, ex in enumerate(kinds):
        model = ex.definition.model
        out.append(f"/* kind {k}: model '{_c_comment(model.name)}', "
                   f"protocol '{_c_comment(ex.definition.protocol.name)}'"
                   f"{'' if ex.definition.use_ndo else ', no NDO'} */\n")
        out.append(c_kernel(ex, f"kind{k}_messages",
                            [("msg", ex.messages())],
                            doc="the messages (Protocol.messages)"))
        outs = network.protocol_spec.outputs(model.n, model.m, model.s)
        ymat = sp.Matrix.vstack(*[ex.signals[sig] for _, sig, _ in outs])
        if ex.nxc:
            out.append(c_kernel(ex, f"kind{k}_initial",
                                [("xn", sp.Matrix.vstack(*ex.initial))],
                                doc="the controller states' start values "
                                    "(Block.initial)"))
        out.append(c_kernel(ex, f"kind{k}_eval",
                            [("dxp", ex.plant_rhs),
                             ("dxc", ex.state_derivatives()),
                             ("y", ymat)],
                            doc="the plant's and controller's derivatives"
                                " and the outputs (Protocol.outputs)"))
    # tables
    rowptr, col, w = [0], [], []
    for i in range(N):
        for nb, wij in top.neighbours(i).items():
            col.append(names.index(nb))
            w.append(float(wij))
        rowptr.append(len(col))
    deg = [float(sum(top.neighbours(i).values())) for i in range(N)]
    nmsg = kinds[0].nmsg
    ndist = [len(exs[i].arrays["dist"]) for i in range(N)]
    dist_off = list(np.cumsum([0] + ndist[:-1]))
    ch_first = dist_off             # channel index = dist offset
    tables = [
        f"#define NAGENTS {N}", f"#define NMSG {nmsg}", f"#define M {m}",
        f"#define NV {len(kinds[0].arrays['lead']) - 3 * m}",
        f"#define NDIST {sum(ndist)}",
        _c_array("int", "rowptr", rowptr), _c_array("int", "col", col),
        _c_array("double", "weight", w), _c_array("double", "deg", deg),
        _c_array("double", "pin", [float(h) for h in top.h]),
        _c_array("int", "kind", kind_of), _c_array("int", "x_off", x_off),
        _c_array("int", "xc_off", [x_off[i] + len(exs[i].arrays["xp"])
                                   for i in range(N)]),
        _c_array("int", "nxc", [exs[i].nxc for i in range(N)]),
        f"#define INIT_ROUNDS {_init_rounds(exs)}",
        _c_array("int", "u_off", u_off), _c_array("int", "y_off", y_off),
        _c_array("int", "p_off", p_off),
        _c_array("int", "dist_off", ch_first),
        _c_array("int", "ndist", ndist),
        _c_array("int", "ch_terms", ch_terms), _c_array("int", "ch_p", ch_p),
        _c_array("int", "lead_terms", lead_terms),
        _c_array("int", "lead_p", lead_p)]
    out.append("\n".join(tables) + "\n\n")
    calls_msg = "\n".join(
        f"        case {k}: kind{k}_messages({_args('i')}, msg + i * NMSG); "
        f"break;" for k in range(len(kinds)))
    calls_eval = "\n".join(
        f"        case {k}: kind{k}_eval({_args('i', nbr='nbr')}, "
        f"dx + x_off[i], dx + xc_off[i], y + y_off[i]); break;"
        for k in range(len(kinds)))
    calls_init = "\n".join(
        f"            case {k}: kind{k}_initial({_args('i', nbr='nbr')}, "
        f"xn + xc_off[i]); break;" if ex.nxc else
        f"            case {k}: break;" for k, ex in enumerate(kinds))
    out.append(_NETWORK_EVAL.format(exo_fill=_exosystem_fill(network),
                                    calls_msg=calls_msg,
                                    calls_eval=calls_eval,
                                    calls_init=calls_init,
                                    ny=V.n("y")))
    out.append(V.tables())
    return V, "".join(out)


def _state_label(agent, block, signal):
    """The interconnect's name of a block state: ``A1_ndo1_eta1[0]``
    (python-control prefixes a subsystem's state with its name)."""
    return closed_loop_label(block_name(agent, block), signal)


def _plant_state_labels(agent, n, m):
    """``A1_plant_x1[0]`` ...: the plant's states, level by level."""
    return [_state_label(agent, "plant", lab) for q in range(1, n + 1)
            for lab in vec(f"x{q}", m)]


def _controller_state_labels(agent, ex):
    """``[(label, block, state entry)]`` of the controller's states, in
    block order: ``A1_ndo1_eta1[0]`` ..."""
    return [(_state_label(agent, blk, lab), blk, lab)
            for blk, st, syms, _ in ex.states for lab in vec(st, syms.rows)]


#: What the modelDescription says of the gains and the computed starts.
_GAIN_NOTE = ("The controller states' start values are computed at "
              "fmi2ExitInitializationMode from the parameters, the plant "
              "states and the inputs (unless set).  Every entry of a matrix "
              "gain is a separate parameter, set individually; the FMU does "
              "not check that C^q is symmetric positive definite: set "
              "C[r,c] and C[c,r] together.")


def _init_rounds(exs):
    """How often the start values are evaluated: once per controller state
    vector plus one (a filter's start reads the level below), as in
    `initial_point`."""
    return max(len(ex.states) for ex in exs) + 1


def _args(i, nbr="zero_nbr"):
    return (f"x + x_off[{i}], x + xc_off[{i}], {nbr}, lead, g, "
            f"p + p_off[{i}], dist + dist_off[{i}]")


_NETWORK_EVAL = """\
/* a sum of sinusoids and its k-th derivative at t: parameters at p[0]
   (offset), then (amplitude, frequency, phase) per term */
static double sinusoids(const double *p, int nterms, int k, double t)
{{
    double acc = 0.0;
    int j;
    for (j = 0; j < nterms; j++) {{
        const double A = p[1 + 3 * j], w = p[2 + 3 * j], ph = p[3 + 3 * j];
        const double a = k == 0 ? A : (k == 1 ? A * w : A * w * w);
        acc += a * sin(w * t + (ph + k * M_PI / 2));
    }}
    return k == 0 ? acc + p[0] : acc;
}}

/* the leader's yr, dyr, ddyr (and its exosystem state, NV entries) and
   every agent's external disturbances
   d^q (parameters plus the inputs) at t */
static void signals(double t, const double *u, const double *p,
                    double *lead, double *dist)
{{
    int i, k, l;
    for (k = 0; k < 3; k++)
        for (l = 0; l < M; l++)
            lead[k * M + l] = sinusoids(p + lead_p[l], lead_terms[l], k, t);
{exo_fill}
    for (i = 0; i < NAGENTS; i++)
        for (l = 0; l < ndist[i]; l++) {{
            const int c = dist_off[i] + l;
            dist[c] = sinusoids(p + ch_p[c], ch_terms[c], 0, t)
                      + u[u_off[i] + l];
        }}
}}

/* pass 1: every agent's messages (they do not read the neighbours) */
static void messages(const double *x, const double *p, const double *lead,
                     const double *dist, const double *zero_nbr,
                     double *msg)
{{
    double g[2];
    int i;
    for (i = 0; i < NAGENTS; i++) {{
        g[0] = deg[i];
        g[1] = pin[i];
        switch (kind[i]) {{
{calls_msg}
        }}
    }}
}}

/* the aggregates sum_j a_ij msg_j of agent i (CSR) */
static void aggregate(int i, const double *msg, double *nbr)
{{
    int j, k;
    for (k = 0; k < NMSG; k++)
        nbr[k] = 0.0;
    for (j = rowptr[i]; j < rowptr[i + 1]; j++)
        for (k = 0; k < NMSG; k++)
            nbr[k] += weight[j] * msg[col[j] * NMSG + k];
}}

/* The controller states' start values (Block.initial: eta(0) = Dhat0 -
   P(x(0)), a filter at its input alpha^q(0), ...) from the parameters, the
   plant states and the inputs, evaluated in rounds (every agent's messages,
   then every agent's initial values, INIT_ROUNDS times) as masndo's
   ClosedLoop.initial_state does; a state with given[k] (set through
   fmi2SetReal) keeps its value. */
void ode_initial(double t, double *x, const double *u, const double *p,
                 const unsigned char *given)
{{
    double lead[3 * M + NV], dist[NDIST], msg[NAGENTS * NMSG], nbr[NMSG];
    double zero_nbr[NMSG], g[2], xn[ODE_NX];
    int r, i, k;
    signals(t, u, p, lead, dist);
    for (k = 0; k < NMSG; k++)
        zero_nbr[k] = 0.0;
    for (r = 0; r < INIT_ROUNDS; r++) {{
        messages(x, p, lead, dist, zero_nbr, msg);
        for (i = 0; i < NAGENTS; i++) {{
            aggregate(i, msg, nbr);
            g[0] = deg[i];
            g[1] = pin[i];
            switch (kind[i]) {{
{calls_init}
            }}
        }}
        for (i = 0; i < NAGENTS; i++)
            for (k = xc_off[i]; k < xc_off[i] + nxc[i]; k++)
                if (!given[k])
                    x[k] = xn[k];
    }}
}}

void ode_eval(double t, const double *x, const double *u, const double *p,
              double *dx, double *y)
{{
    double lead[3 * M + NV], dist[NDIST], msg[NAGENTS * NMSG], nbr[NMSG];
    double zero_nbr[NMSG], g[2];
    int i, k, l;
    signals(t, u, p, lead, dist);
    for (k = 0; k < NMSG; k++)
        zero_nbr[k] = 0.0;
    messages(x, p, lead, dist, zero_nbr, msg);
    /* pass 2: the aggregates, then everything */
    for (i = 0; i < NAGENTS; i++) {{
        aggregate(i, msg, nbr);
        g[0] = deg[i];
        g[1] = pin[i];
        switch (kind[i]) {{
{calls_eval}
        }}
    }}
    for (l = 0; l < M; l++)
        y[{ny} - M + l] = lead[l];
}}

"""

_ODE_HEADER = """\
/* ode.c, generated by masndo.fmu.network_export from the protocol's
   definition (masndo.fmu.protocol_codegen) with SymPy's C99 printer:
   {what}.  Do not edit: re-export instead. */
#include <math.h>
#include <string.h>
#include "masndo_ode.h"

#ifndef M_PI
#define M_PI 3.14159265358979323846
#endif
#ifndef M_E
#define M_E 2.71828182845904523536
#endif

"""


def _c_array(ctype, name, values):
    vals = list(values) or [0]
    if ctype == "double":
        body = ", ".join(repr(float(v)) for v in vals)
    else:
        body = ", ".join(str(int(v)) for v in vals)
    return f"static const {ctype} {name}[{len(vals)}] = {{{body}}};"


class _Vars:
    """The FMU's Real variables by kind, in value-reference order."""

    KINDS = ("u", "x", "y", "p")

    def __init__(self):
        self.items = {k: [] for k in self.KINDS}
        #: per output and per state derivative, the knowns it depends on:
        #: sets of ("u", input index) and ("x", state index)
        self.deps = {"y": [], "dx": []}
        #: names of the states whose start the FMU computes (initial
        #: approx; `ode_initial`)
        self.computed = set()
        #: names of the parameters that are constants (local, variability
        #: constant: not settable; `_exosystem_constants`)
        self.constant = set()

    def add(self, kind, name, start, desc, computed=False, constant=False):
        self.items[kind].append((name, float(start), desc))
        if computed:
            self.computed.add(name)
        if constant:
            self.constant.add(name)

    def n(self, kind):
        return len(self.items[kind])

    def ordered(self):
        """``[(vr, name, kind, start, desc)]``: u, x, der(x), y, p,
        cs_step."""
        out = []
        for kind in ("u", "x", "dx", "y", "p"):
            src = self.items["x" if kind == "dx" else kind]
            for name, start, desc in src:
                if kind == "dx":
                    name, start, desc = f"der({name})", 0.0, \
                        f"time derivative of {name}"
                elif kind == "y":
                    start = 0.0
                out.append((len(out), name, kind, start, desc))
        return out

    def tables(self):
        rows = self.ordered()
        names = ", ".join(f'"{_c_string(r[1])}"' for r in rows) + \
            ', "cs_step"'
        starts = ", ".join(repr(r[3]) for r in rows) + ", 0.0"
        return (f"const char *const ode_names[ODE_NR] = {{{names}}};\n"
                f"const double ode_start[ODE_NR] = {{{starts}}};\n")


def _config(V, identifier, name, guid, cs_step):
    return "\n".join([
        "/* ode_config.h: sizes of the masndo FMU "
        f"'{_c_comment(name)}'.", "   Generated by masndo.fmu.network_"
        "export; do not edit. */",
        "#ifndef ODE_CONFIG_H", "#define ODE_CONFIG_H", "",
        f'#define ODE_IDENTIFIER "{_c_string(identifier)}"',
        f'#define ODE_NAME "{_c_string(name)}"',
        f'#define ODE_GUID "{_c_string(guid)}"',
        f"#define ODE_NU {V.n('u')}", f"#define ODE_NX {V.n('x')}",
        f"#define ODE_NY {V.n('y')}", f"#define ODE_NP {V.n('p')}",
        f"#define ODE_CS_STEP_DEFAULT {float(cs_step)!r}", "", "#endif", ""])


def _xml(V, identifier, name, guid, cs_step, description):
    from masndo import __version__
    root = ET.Element("fmiModelDescription", {
        "fmiVersion": "2.0", "modelName": name, "guid": guid,
        "description": description,
        "generationTool": f"masndo {__version__} "
                          f"(masndo.fmu.network_export)",
        "variableNamingConvention": "flat",
        "numberOfEventIndicators": "0"})
    common = {"modelIdentifier": identifier,
              "canGetAndSetFMUstate": "true",
              "canSerializeFMUstate": "false",
              "providesDirectionalDerivative": "false",
              "canNotUseMemoryManagementFunctions": "false",
              "canBeInstantiatedOnlyOncePerProcess": "false",
              "needsExecutionTool": "false"}
    me = ET.SubElement(root, "ModelExchange", {
        **common, "completedIntegratorStepNotNeeded": "true"})
    cs = ET.SubElement(root, "CoSimulation", {
        **common, "canHandleVariableCommunicationStepSize": "true",
        "canInterpolateInputs": "false", "maxOutputDerivativeOrder": "0",
        "canRunAsynchronuously": "false"})
    for kind in (me, cs):
        files = ET.SubElement(kind, "SourceFiles")
        for f in SOURCE_FILES:
            ET.SubElement(files, "File", {"name": f})
    cats = ET.SubElement(root, "LogCategories")
    for cat, text in (("logStatusError", "why a call returned fmi2Error"),
                      ("logStatusWarning", "warnings and discarded status "
                                           "queries"),
                      ("logCalls", "every FMI call (with loggingOn)")):
        ET.SubElement(cats, "Category", {"name": cat, "description": text})
    ET.SubElement(root, "DefaultExperiment", {
        "startTime": "0.0", "stopTime": "10.0", "tolerance": "1e-06"})
    mv = ET.SubElement(root, "ModelVariables")
    rows = V.ordered()
    nx = V.n("x")
    x_index = {}
    idx = {"y": [], "dx": [], "x0": []}
    for k, (vr, vname, kind, start, desc) in enumerate(rows, start=1):
        attrs = {"name": vname, "valueReference": str(vr),
                 "description": desc}
        real = {}
        if kind == "u":
            attrs.update(causality="input", variability="continuous")
            real["start"] = repr(start)
        elif kind == "x":
            # a computed start (ode_initial) is an FMI 2.0 "approx" start:
            # settable before initialization, changed by the FMU
            attrs.update(causality="local", variability="continuous",
                         initial="approx" if vname in V.computed
                         else "exact")
            real["start"] = repr(start)
            x_index[len(x_index)] = k
            if vname in V.computed:
                idx["x0"].append(k)
        elif kind == "dx":
            attrs.update(causality="local", variability="continuous",
                         initial="calculated")
            real["derivative"] = str(x_index[len(idx["dx"])])
            idx["dx"].append(k)
        elif kind == "y":
            attrs.update(causality="output", variability="continuous",
                         initial="calculated")
            idx["y"].append(k)
        elif vname in V.constant:   # compiled into the code it feeds
            attrs.update(causality="local", variability="constant",
                         initial="exact")
            real["start"] = repr(start)
        else:
            attrs.update(causality="parameter", variability="fixed",
                         initial="exact")
            real["start"] = repr(start)
        sv = ET.SubElement(mv, "ScalarVariable", attrs)
        ET.SubElement(sv, "Real", real)
    sv = ET.SubElement(mv, "ScalarVariable", {
        "name": "cs_step", "valueReference": str(len(rows)),
        "description": "Co-Simulation only: fixed RK4 sub-step (s); the "
                       "last sub-step of each fmi2DoStep is shortened to "
                       "land on the communication point",
        "causality": "parameter", "variability": "fixed",
        "initial": "exact"})
    ET.SubElement(sv, "Real", {"start": repr(float(cs_step))})
    assert len(idx["dx"]) == nx == len(V.deps["dx"])
    assert len(idx["y"]) == len(V.deps["y"])
    nu = V.n("u")

    def dependencies(dep):
        """ModelVariables indices (1-based) of the knowns in `dep`."""
        return " ".join(str(k + 1 if kind == "u" else nu + k + 1)
                        for kind, k in sorted(dep))

    ms = ET.SubElement(root, "ModelStructure")
    outs = ET.SubElement(ms, "Outputs")
    for k, dep in zip(idx["y"], V.deps["y"]):
        ET.SubElement(outs, "Unknown", {"index": str(k),
                                        "dependencies": dependencies(dep)})
    ders = ET.SubElement(ms, "Derivatives")
    for k, dep in zip(idx["dx"], V.deps["dx"]):
        ET.SubElement(ders, "Unknown", {"index": str(k),
                                        "dependencies": dependencies(dep)})
    init = ET.SubElement(ms, "InitialUnknowns")
    for k in sorted(idx["y"] + idx["dx"] + idx["x0"]):
        ET.SubElement(init, "Unknown", {"index": str(k)})
    ET.indent(root, space="  ")
    return ('<?xml version="1.0" encoding="UTF-8"?>\n'
            + ET.tostring(root, encoding="unicode") + "\n")


def _documentation(V, identifier, title, guid, cs_step, text):
    rows = "\n".join(
        f"<tr><td><code>{html.escape(name)}</code></td><td>{kind}</td>"
        f"<td>{start!r}</td><td>{html.escape(desc)}</td></tr>"
        for _, name, kind, start, desc in V.ordered() if kind != "dx")
    return f"""<!DOCTYPE html>
<html><head><meta charset="utf-8"><title>{html.escape(identifier)}</title>
</head><body>
<h1>{html.escape(title)}</h1>
<p>FMI 2.0, Model Exchange and Co-Simulation, generated by masndo from the
protocol's symbolic definition.  GUID <code>{html.escape(guid)}</code>.</p>
<p>{html.escape(text)}</p>
<h2>Co-Simulation</h2>
<p>Classical RK4 with the fixed sub-step <code>cs_step</code> (default
{float(cs_step)!r} s), inputs held over each communication step; the last
sub-step of a step is shortened to land exactly on the communication
point.  Global error O(cs_step^4).</p>
<h2>Variables</h2>
<table border="1"><tr><th>name</th><th>kind</th><th>start</th>
<th>description</th></tr>
{rows}
</table>
<h2>Rebuilding</h2>
<pre>gcc {' '.join(_ex._CFLAGS)} -I sources -o binaries/&lt;platform&gt;/{html.escape(identifier)}.so sources/ode.c sources/masndo_ode_fmu.c -lm</pre>
</body></html>
"""


def _check_path(path, example):
    path = os.path.abspath(os.fspath(path))
    if not path.lower().endswith(".fmu"):
        raise FMUError(f"the output {path!r} must end in .fmu (FMI requires"
                       f" the extension); e.g. {example}")
    parent = os.path.dirname(path)
    if not os.path.isdir(parent):
        raise FMUError(f"the directory {parent!r} of the output does not "
                       f"exist; create it first")
    if os.path.isdir(path):
        raise FMUError(f"the output {path!r} is a directory; give a file "
                       f"name ending in .fmu")
    try:
        check_writable(path, what="the output")
    except OutputDirectoryError as exc:
        raise FMUError(str(exc)) from None
    return path


def _build(V, ode_c, path, identifier, name, cs_step, description, cc):
    cs_step = _ex._check_cs_step(cs_step)
    runtime = {f: _ex._runtime_text(f) for f in RUNTIME_FILES}
    guid = _ex._guid(identifier, ode_c, runtime, cs_step)
    sources = {"ode.c": ode_c,
               "ode_config.h": _config(V, identifier, name, guid, cs_step),
               **runtime}
    xml = _xml(V, identifier, name, guid, cs_step, description)
    platform, ext = _ex._platform()
    compiler = _ex._find_compiler(cc)
    with tempfile.TemporaryDirectory(prefix="masndo-fmu-") as work:
        src = os.path.join(work, "sources")
        os.makedirs(src)
        for fname, text in sources.items():
            _ex._write(os.path.join(src, fname), text)
        bindir = os.path.join(work, "binaries", platform)
        os.makedirs(bindir)
        binary = os.path.join(bindir, identifier + ext)
        _ex._compile(compiler, src, binary, SOURCE_FILES)
        _ex._write(os.path.join(work, "modelDescription.xml"), xml)
        docdir = os.path.join(work, "documentation")
        os.makedirs(docdir)
        _ex._write(os.path.join(docdir, "_main.html"), _documentation(
            V, identifier, name, guid, cs_step, description))
        try:
            with atomic_file(path, binary=True) as fh:
                _ex._zip(work, fh)
                fh.flush()
                problems = _ex._validate(fh.name)
                if problems:
                    raise FMUError(problems, header=(
                        f"internal error: the FMU {name!r} does not pass "
                        f"fmpy.validate_fmu (please report):"))
        except OSError as exc:
            raise FMUError(f"could not write {path!r}: {exc}; check that "
                           f"its directory is writable and has space") \
                from None
    return path


def export_network_fmu(network: Network | Scenario,
                       path: str | os.PathLike[str],
                       cs_step: float = _ex.DEFAULT_CS_STEP,
                       params: Mapping[str, npt.ArrayLike] | None = None, *,
                       cc: str | None = None, name: str | None = None,
                       options: Mapping[str, str] | None = None,
                       continuous: bool = False) -> str:
    """Export the whole closed loop of `network` as one FMI 2.0 FMU.

    Every plant and controller, the graph, the leader and the
    disturbances, on the generic ODE runtime, with Model Exchange and
    Co-Simulation (module docstring: the variables and their names).

    Parameters
    ----------
    network : Network or Scenario
        The network (a scenario: its network).
    path : str or os.PathLike
        The ``.fmu`` to write (replaced atomically; nothing is left on
        failure).
    cs_step : float
        Default of the Co-Simulation RK4 sub-step parameter ``cs_step``.
    params : dict, optional
        python-control parameter names (`masndo.protocols.params`) for the
        gains' and model parameters' start values.
    cc : str, optional
        The C compiler (``$CC``, else ``gcc``).
    name : str, optional
        The FMU's model name (``masndo.network`` by default).
    options : dict, optional
        What the messages call ``cs_step`` and `continuous` (the command
        line passes ``{"cs_step": "--cs-step", "continuous":
        "--continuous"}``).
    continuous : bool
        Accept a scenario with ``[sampling]`` and export its continuous
        loop (masndo runs that scenario sampled; the FMU does not sample).
        False (the default) refuses such a scenario.

    Returns
    -------
    str
        The absolute path of the FMU.

    Raises
    ------
    FMUError
        A network the FMU cannot represent (every problem listed), a
        scenario with ``[sampling]`` (unless `continuous`), a bad path or
        ``cs_step``, no compiler.
    SettingsError
        `params` names no parameter of the loop, gives a bare and a
        per-agent name for one gain, or a value its gain refuses
        (`masndo.protocols.params`).

    Examples
    --------
    The shipped ``paper`` scenario (four agents) as one FMU:

    >>> from masndo.fmu import check_fmu, export_network_fmu
    >>> scenario = masndo.load_scenario("paper")
    >>> path = export_network_fmu(scenario, "loop.fmu")
    >>> md = check_fmu(path)
    >>> md.modelName, md.numberOfContinuousStates
    ('masndo.network', 40)
    >>> names = {c: [v.name for v in md.modelVariables if v.causality == c]
    ...          for c in ("input", "output", "parameter")}
    >>> names["input"][:3], names["output"][-2:]
    (['A1_d1[0]', 'A1_d1[1]', 'A1_d2[0]'], ['yr[0]', 'yr[1]'])
    >>> names["parameter"][:2]
    ['A1_C1[0,0]', 'A1_C1[0,1]']
    """
    network = _network(network, continuous,
                       (options or {}).get("continuous", "continuous=True"))
    cs_step = _ex._check_cs_step(cs_step, _ex._names(options))
    if params:
        from masndo.protocols.params import check_params
        check_params(network.names, [network.definition(i) for i in
                                     range(network.topology.N)], params)
    path = _check_path(path, "export_network_fmu(scenario, 'loop.fmu')")
    V, ode_c = _network_spec(network, cs_step, params)
    top = network.topology
    name = name or "masndo.network"
    ident = _ex._identifier(name.replace("masndo.", "", 1))
    desc = (f"masndo closed loop: {top.N} agents {', '.join(top.names[:6])}"
            f"{' ...' if top.N > 6 else ''}, protocol "
            f"{network.protocol_spec.name!r}"
            f"{'' if network.use_ndo else ' without NDO'}: plants, "
            f"controllers, graph, leader and disturbances.  {_GAIN_NOTE}")
    return _build(V, ode_c, path, ident, name, cs_step, desc, cc)


# -- the controller FMU ------------------------------------------------------

def _controller_spec(network, agent, params=None):
    top = network.topology
    if agent not in network.names:
        raise FMUError(f"no agent {agent!r}; the agents are "
                       f"{network.names}")
    i = network.names.index(agent)
    _refuse(network, [i], what=f"controller of agent {agent}")
    d = network.definition(i)
    ex = agent_expressions(d)
    model = d.model
    n, m, s = model.n, model.m, model.s
    xp0, xc0, msgs0 = initial_point(network, params=params)
    outs = [("u", "u", s)]
    for msg, _, size in ex.msg_layout:
        if d.publisher.get(msg) != "plant":
            outs.append((msg, msg, size))
    for label, sig, size in network.protocol_spec.outputs(n, m, s):
        if d.publisher.get(sig, "plant") == "plant" or sig == "u" or \
                any(sig == o[1] for o in outs):
            continue
        outs.append((label, sig, size))
    ymat = sp.Matrix.vstack(*[ex.signals[sig] for _, sig, _ in outs])
    leaders = ex.reads_leader([ymat, ex.state_derivatives()])
    V = _Vars()
    nbs = list(top.neighbours(i).items())
    index = {nm: j for j, nm in enumerate(network.names)}
    labels = [lab for q in range(1, n + 1) for lab in vec(f"x{q}", m)]
    for k, lab in enumerate(labels):
        q, l = divmod(k, m)
        V.add("u", lab, float(xp0[i][k]),
              f"the plant's state x^{q + 1}_{l}")
    for nb, _ in nbs:
        for msg, off, size in ex.msg_layout:
            for l, lab in enumerate(vec(msg, size)):
                V.add("u", neighbour_signal(nb, lab),
                      float(msgs0[index[nb]][off + l]),
                      f"neighbour {nb}'s message {msg}[{l}]")
    lead0 = _leader_values(network, 0.0)
    nlead = len(ex.arrays["lead"])         # 3 m, and the exosystem's k
    for sig in leaders:
        k = LEADER_SIGNALS.index(sig)
        for l, lab in enumerate(vec(sig, _lead_size(sig, m, nlead))):
            V.add("u", lab, float(lead0[k * m + l]),
                  f"the leader's {sig}[{l}]")
    for k, (label, blk, st) in enumerate(_controller_state_labels(agent,
                                                                  ex)):
        V.add("x", label, float(xc0[i][k]),
              f"state {st} of block {blk} (computed at "
              f"fmi2ExitInitializationMode from the parameters and the "
              f"inputs, unless set)", computed=True)
    for label, sig, size in outs:
        for l, lab in enumerate(vec(label, size)):
            V.add("y", lab, 0.0, f"signal {sig}[{l}]")
    vals = _flat(network, i, params)
    for (name, idx, _), v in zip(parameter_entries(d), vals):
        V.add("p", _entry_name(name, idx), float(v),
              "model parameter" if name == "model" else f"gain {name}")
    np_gain = len(vals)
    for nb, wij in nbs:
        V.add("p", f"a_{nb}", float(wij), f"the weight a_ij of neighbour "
              f"{nb} (the degree is the sum of the weights)")
    V.add("p", "h", float(top.h[i]), "the pinning h_i (0: not pinned)")
    # ModelStructure
    nxp, nmsg = len(ex.arrays["xp"]), ex.nmsg
    lead_input = {}
    off = nxp + len(nbs) * nmsg
    for sig in leaders:
        k = LEADER_SIGNALS.index(sig)
        size = _lead_size(sig, m, nlead)
        for l in range(size):
            lead_input[k * m + l] = off + l
        off += size
    for part, mat in (("dx", ex.state_derivatives()), ("y", ymat)):
        for row in ex.reads(mat):
            dep = set()
            for a, k in row:
                if a == "xp":
                    dep.add(("u", k))
                elif a == "xc":
                    dep.add(("x", k))
                elif a == "nbr":
                    dep |= {("u", nxp + j * nmsg + k)
                            for j in range(len(nbs))}
                elif a == "lead" and k in lead_input:
                    dep.add(("u", lead_input[k]))
            V.deps[part].append(dep)
    # C
    text = [_ODE_HEADER.format(what=f"the controller of agent {agent} "
                               f"(model {model.name!r}, protocol "
                               f"{d.protocol.name!r})")]
    text.append(c_kernel(ex, "controller",
                         [("dxc", ex.state_derivatives()), ("y", ymat)],
                         doc="the controller's derivatives and outputs"))
    lead_fill = []
    off = nxp + len(nbs) * nmsg
    for sig in leaders:
        k = LEADER_SIGNALS.index(sig)
        size = _lead_size(sig, m, nlead)
        lead_fill.append(f"    for (l = 0; l < {size}; l++) lead[{k * m} + l]"
                         f" = u[{off} + l];")
        off += size
    nnb = len(nbs)
    nxc = ex.nxc
    if nxc:
        text.append(c_kernel(ex, "controller_initial",
                             [("xn", sp.Matrix.vstack(*ex.initial))],
                             doc="the controller states' start values "
                                 "(Block.initial)"))
        init_body = f"""\
    double nbr[{max(nmsg, 1)}], lead[{nlead}], g[2], dist[{nxp}];
    double xn[{nxc}];
    int r, k;
    (void)t;
    gather(u, p, nbr, lead, g, dist);
    for (r = 0; r < {_init_rounds([ex])}; r++) {{
        controller_initial(u, x, nbr, lead, g, p, dist, xn);
        for (k = 0; k < {nxc}; k++)
            if (!given[k])
                x[k] = xn[k];
    }}"""
    else:
        init_body = """\
    (void)t;
    (void)x;
    (void)u;
    (void)p;
    (void)given;"""
    text.append(f"""\
/* the inputs as the kernels' arrays: the aggregates sum_j a_ij msg_j of
   the neighbours' message inputs, the leader's signals, deg and h */
static void gather(const double *u, const double *p, double *nbr,
                   double *lead, double *g, double *dist)
{{
    int j, k, l;
    (void)j;
    (void)k;
    for (l = 0; l < {nlead}; l++) lead[l] = 0.0;
    for (l = 0; l < {nxp}; l++) dist[l] = 0.0;
{chr(10).join(lead_fill)}
    g[0] = 0.0;
    for (k = 0; k < {nmsg}; k++) nbr[k] = 0.0;
    for (j = 0; j < {nnb}; j++) {{
        const double w = p[{np_gain} + j];
        g[0] += w;
        for (k = 0; k < {nmsg}; k++)
            nbr[k] += w * u[{nxp} + j * {nmsg} + k];
    }}
    g[1] = p[{np_gain + nnb}];
}}

/* The controller states' start values (Block.initial: eta(0) = Dhat0 -
   P(x(0)), a filter at its input alpha^q(0), ...) from the parameters and
   the inputs, in rounds (a filter's start may read the level below); a
   state with given[k] (set through fmi2SetReal) keeps its value. */
void ode_initial(double t, double *x, const double *u, const double *p,
                 const unsigned char *given)
{{
{init_body}
}}

void ode_eval(double t, const double *x, const double *u, const double *p,
              double *dx, double *y)
{{
    double nbr[{max(nmsg, 1)}], lead[{nlead}], g[2], dist[{nxp}];
    (void)t;
    gather(u, p, nbr, lead, g, dist);
    controller(u, x, nbr, lead, g, p, dist, dx, y);
}}

""")
    text.append(V.tables())
    return V, "".join(text)


def export_controller_fmu(network: Network | Scenario, agent: str,
                          path: str | os.PathLike[str],
                          cs_step: float = _ex.DEFAULT_CS_STEP,
                          params: Mapping[str, npt.ArrayLike] | None = None,
                          *, cc: str | None = None,
                          options: Mapping[str, str] | None = None,
                          continuous: bool = False) -> str:
    """Export agent `agent`'s controller as an FMI 2.0 FMU (ME + CS).

    Its inputs are the agent's plant states, its neighbours' messages and
    the leader's signals it reads; its outputs ``u``, its messages and
    its diagnostic signals (module docstring: the variables and their
    names).

    Parameters
    ----------
    network : Network or Scenario
        The network the agent belongs to (a scenario: its network).
    agent : str
        The agent's name (``A2``).
    path : str or os.PathLike
        The ``.fmu`` to write.
    cs_step : float
        Default Co-Simulation RK4 sub-step (s).
    params : dict, optional
        python-control parameter names for the gains' start values.
    cc : str, optional
        The C compiler.
    options : dict, optional
        What the messages call ``cs_step`` and `continuous`, as for
        `export_network_fmu`.
    continuous : bool
        Accept a scenario with ``[sampling]`` and export the continuous
        controller, as for `export_network_fmu`.

    Returns
    -------
    str
        The absolute path of the FMU.

    Raises
    ------
    FMUError
        Unknown agent, an agent the FMU cannot represent, a scenario with
        ``[sampling]`` (unless `continuous`), bad path, no compiler.
    SettingsError
        `params` names no parameter of the loop, gives a bare and a
        per-agent name for one gain, or a value its gain refuses
        (`masndo.protocols.params`).

    Examples
    --------
    Agent A2 of the shipped ``paper`` scenario, with ``C1 = 5 I``:

    >>> from masndo.fmu import check_fmu, export_controller_fmu
    >>> scenario = masndo.load_scenario("paper")
    >>> path = export_controller_fmu(scenario, "A2", "A2.fmu",
    ...                              params={"A2_C1": 5.0})
    >>> md = check_fmu(path)
    >>> md.modelName, md.numberOfContinuousStates
    ('masndo.controller_A2', 6)
    >>> [v.name for v in md.modelVariables if v.causality == "input"]
    ['x1[0]', 'x1[1]', 'x2[0]', 'x2[1]', 'A1__x1[0]', 'A1__x1[1]',
     'A1__v[0]', 'A1__v[1]', 'A3__x1[0]', 'A3__x1[1]', 'A3__v[0]',
     'A3__v[1]', 'yr[0]', 'yr[1]', 'dyr[0]', 'dyr[1]']
    >>> [(v.name, v.start) for v in md.modelVariables
    ...  if v.name.startswith("C1[")]
    [('C1[0,0]', '5.0'), ('C1[0,1]', '0.0'), ('C1[1,0]', '0.0'),
     ('C1[1,1]', '5.0')]
    >>> export_controller_fmu(scenario, "A9", "A9.fmu")
    Traceback (most recent call last):
    ...
    masndo.errors.FMUError: no agent 'A9'; the agents are ['A1', 'A2',
    'A3', 'A4']
    """
    network = _network(network, continuous,
                       (options or {}).get("continuous", "continuous=True"))
    cs_step = _ex._check_cs_step(cs_step, _ex._names(options))
    path = _check_path(path, "export_controller_fmu(scenario, 'A2', "
                             "'A2.fmu')")
    if params:
        from masndo.protocols.params import check_params
        check_params(network.names, [network.definition(i) for i in
                                     range(network.topology.N)], params)
    V, ode_c = _controller_spec(network, agent, params)
    proto = network.protocol_spec.name
    name = f"masndo.controller_{agent}"
    desc = (f"masndo controller of agent {agent} (protocol {proto!r}"
            f"{'' if network.use_ndo else ', no NDO'}): inputs its plant's "
            f"states, its neighbours' messages and the leader's signals; "
            f"outputs u, its messages and its diagnostic signals.  "
            f"{_GAIN_NOTE}")
    return _build(V, ode_c, path, _ex._identifier(f"controller_{agent}"),
                  name, cs_step, desc, cc)
