"""The parameters of a loop: every agent's gains and model parameters,
under the names python-control's ``params`` use.

Names: ``<agent>_<name>`` sets one agent's value (``A1_C1``, ``A2_tau1``,
``A3_c`` for a model parameter ``c``); the bare name (``C1``) sets every
agent that has it.  Giving both for one gain is refused (python-control
passes one flat dict to every block, which cannot say which should win).
Values are coerced as the `masndo.Agent` fields are: a matrix gain from a
scalar (times I), a length-m vector (a diagonal) or an (m, m) matrix, a
vector gain from a scalar or a length-m vector.

The generated blocks, the fused kernels and the FMUs all read the values
through `agent_values`, in the flat order of
`masndo.protocols.base.parameter_entries` where the code is compiled.
"""

import difflib
import re

import numpy as np

from masndo.blocks.gains import as_matrix, as_vector
from masndo.errors import SettingsError

__all__ = ["check_names", "default_values", "agent_values", "flat_values", "entry_value",
           "check_params", "check_agent_gains", "FIELD_GAINS", "field_gain",
           "field_gain_problem", "parameter_names", "coerce_gain"]

#: The gains an `masndo.Agent` field holds (`Protocol.gain_values`,
#: `DSCProtocol.gain_values` and `masndo.protocols.saturation` derive them
#: from it): ``(name pattern, Agent field, scenario key)``.  `Agent.gains`
#: may not hold them: one value in one place, so `masndo.monte_carlo`
#: (which scales ``Agent.C``) and `masndo.check_design` (which reads the
#: fields) see the gains the loop runs.
FIELD_GAINS = ((r"C[0-9]+", "C", "C"), (r"tau[0-9]+", "tau", "tau"),
               (r"[Lp][0-9]+", "ndo", "ndo"), (r"Dhat0[0-9]+", "Dhat0",
                                               "Dhat0"),
               (r"umax", "u_max", "u_max"))


def field_gain(name):
    """``(Agent field, scenario key)`` of the gain `name` when an
    `masndo.Agent` field holds it (`FIELD_GAINS`), else None."""
    for pattern, field_name, key in FIELD_GAINS:
        if re.fullmatch(pattern, str(name)):
            return field_name, key
    return None


def field_gain_problem(name):
    """Why `Agent.gains` (the scenario's ``gains``) may not hold `name`,
    with the fix, or None when it may."""
    held = field_gain(name)
    if held is None:
        return None
    field_name, key = held
    return (f"the gain {name!r} is held by `Agent.{field_name}` (the "
            f"scenario's `{key}`); `gains` holds only the gains no Agent "
            f"field holds (such as the leader observer's 'mu'), so that "
            f"one value sits in one place; set `Agent.{field_name}` (the "
            f"scenario's `{key}`) instead")


def default_values(protocol, agent, use_ndo=True, agent_name=None):
    """``{name: value}`` of a resolved `masndo.Agent`: the protocol's
    gains (`Protocol.gain_values`) and the model's parameters.

    Every gain the protocol's blocks read (with the observers when
    `use_ndo`) must have a value, except the gains only a level-q observer
    reads when the agent's level-q observer is a `NonlinearGain` (its
    blocks read P and L from it); one `ProtocolError` lists the missing
    ones."""
    from masndo.errors import ProtocolError
    vals = dict(protocol.gain_values(agent))
    model = agent.model
    u_max = getattr(agent, "u_max", None)
    d = protocol.definition(model, use_ndo, saturate=u_max is not None)
    if d.saturated:
        from masndo.protocols.saturation import GAIN, bound_values
        where = f"agent {agent_name}: u_max" if agent_name else "u_max"
        vals[GAIN] = bound_values(u_max, model.s, where)
    vals.update(_agent_gains(d, agent, agent_name))       # `Agent.gains`
    missing = sorted(name for name, users in d.gain_users.items()
                     if name not in vals and
                     not _nonlinear_observer_gain(users, agent))
    if missing:
        raise ProtocolError(
            f"protocol {protocol.name!r}, "
            f"{'agent ' + agent_name if agent_name else 'an agent'} of model "
            f"{model.name!r}: the blocks "
            f"read gain(s) {missing}, which `gain_values(agent)` does not "
            f"return (it returned {sorted(vals)}); return a value for each "
            f"from `{type(protocol).__name__}.gain_values`")
    vals.update(model.parameter_values(agent.params))
    return vals


def _agent_gains(definition, agent, agent_name=None):
    """``{name: value}`` of `Agent.gains`, coerced as the definition's
    gains of those names (`coerce_gain`); every name an Agent field holds
    (`field_gain_problem`), every name the definition has no gain of and
    every value refused is listed in one `SettingsError`."""
    gains = getattr(agent, "gains", None) or {}
    who = f"agent {agent_name}" if agent_name else "an agent"
    out, problems = {}, []
    known = definition.gains()
    for name, value in gains.items():
        where = f"{who}: gains[{name!r}]"
        held = field_gain_problem(name)
        if held is not None:
            problems.append(f"{where}: {held}")
            continue
        if name not in known:
            problems.append(
                f"{where}: protocol {definition.protocol.name!r} has no gain "
                f"{name!r}; its gains are {sorted(known)}")
            continue
        try:
            out[name] = coerce_gain(definition, name, value, where)
        except ValueError as err:
            problems.append(str(err))
    if problems:
        raise SettingsError(problems, header=f"`gains` of {who}:")
    return out


def check_agent_gains(network):
    """Refuse, in one `SettingsError`, every `Agent.gains` entry of
    `network` that an Agent field holds (`field_gain_problem`), that names
    no gain of its agent's definition or whose value the gain's shape and
    rule refuse."""
    problems = []
    for i, (name, agent) in enumerate(zip(network.names, network.agents)):
        if not agent.gains:
            continue
        try:
            _agent_gains(network.definition(i), agent, name)
        except SettingsError as err:
            problems += list(getattr(err, "problems", None) or [str(err)])
    if problems:
        raise SettingsError(problems, header="`Agent.gains`:")


def _nonlinear_observer_gain(users, agent):
    """Whether a gain read by blocks `users` is read only by observers
    ``ndo{q}`` that are `NonlinearGain` for `agent` (no linear gains)."""
    from masndo.blocks.ndo import is_linear_gain
    ndo = list(getattr(agent, "ndo", None) or [])
    if not users:
        return False
    for b in users:
        q = b[3:]
        if not (b.startswith("ndo") and q.isdigit() and
                0 < int(q) <= len(ndo) and
                not is_linear_gain(ndo[int(q) - 1])):
            return False
    return True


def coerce_gain(definition, name, value, where):
    """`value` as the gain `name` of `definition` takes it: the shape of
    its symbols and the rule it was declared with (`AgentSymbols.gain`:
    ``"spd"`` symmetric positive definite, ``"positive"`` every entry
    > 0, ``"bound"`` every entry > 0 or inf, held as the largest float)."""
    G = definition.gains()[name]
    rule = definition.gain_rule(name)
    m = G.rows
    if rule == "bound":
        from masndo.protocols.saturation import bound_values
        return bound_values(value, m, where)
    if isinstance(definition.symbols.info[G[0]].index, tuple):   # (m, m)
        M = as_matrix(value, m, where, positive_definite=rule == "spd")
        if rule == "positive" and np.any(M <= 0):
            raise SettingsError(f"{where} must be > 0 (every entry; the "
                                f"gain {name!r} is declared 'positive'), "
                                f"got {value!r}")
        return M
    return as_vector(value, m, where, positive=rule == "positive")


def agent_values(definition, agent_name, defaults, params=None,
                 names=None):
    """One agent's values after `params` (python-control's dict): the bare
    name, else ``<agent>_<name>``, else the default.  Returns ``{gain
    name: array, model parameter: float}`` for every name the definition
    uses (or only `names`); a gain without a default that `params` does
    not give (the linear observer gains of an agent whose observer is a
    `NonlinearGain`) is left out.  Every value refused is listed in one
    `SettingsError`."""
    params = params or {}
    out, problems = {}, []
    if names is None:
        names = list(definition.gains()) + sorted(
            definition.model.parameters)
    for name in names:
        key = f"{agent_name}_{name}"
        if name in params:
            v, where = params[name], f"params[{name!r}]"
        elif key in params:
            v, where = params[key], f"params[{key!r}]"
        else:
            if name in defaults:
                out[name] = defaults[name]
            continue
        if name in definition.gains():
            try:
                out[name] = coerce_gain(definition, name, v, where)
            except ValueError as err:
                problems.append(f"agent {agent_name}: {err}")
            continue
        try:
            v = float(v)
        except (TypeError, ValueError):
            problems.append(f"agent {agent_name}: {where} must be a number, "
                            f"got {v!r}")
            continue
        if not np.isfinite(v):
            problems.append(f"agent {agent_name}: {where} must be finite, "
                            f"got {v}")
            continue
        out[name] = v
    if problems:
        # each problem names the agent, so a caller collecting several
        # agents' can list ``err.problems`` flat under its own header
        raise SettingsError(problems, header=f"`params` for agent "
                            f"{agent_name}:")
    return out


def entry_value(values, name, idx):
    """The value of one `parameter_entries` entry: a model parameter
    (``name == "model"``, `idx` its name) or entry `idx` of gain `name`
    (a (row, col) pair, or an int: the row-major entry)."""
    if name == "model":
        return float(values[idx])
    v = np.asarray(values[name], dtype=float)
    if not v.ndim:
        return float(v)
    return float(v[idx] if isinstance(idx, tuple) else v.reshape(-1)[idx])


def flat_values(definition, values):
    """The values in the flat order of `parameter_entries` (a float
    array), as compiled code reads them."""
    from masndo.protocols.base import parameter_entries
    out = []
    for name, idx, _ in parameter_entries(definition):
        out.append(entry_value(values, name, idx))
    return np.array(out, dtype=float)


def parameter_names(names, definitions):
    """Every parameter name of a loop: for agents `names` with
    `definitions` (one `AgentDefinition` each), the per-agent names
    ``A1_C1`` ..., in agent order, then nothing else (the bare names are
    accepted but not listed)."""
    out = []
    for agent, d in zip(names, definitions):
        for name in _names(d):
            out.append(f"{agent}_{name}")
    return out


def check_params(names, definitions, params, available=None):
    """Refuse, with every problem in one `SettingsError`, a `params` dict
    with names no agent has, or a bare and a per-agent name for the same
    gain.  `available`, the per-agent names a built loop's blocks take
    (``loop.params``), narrows the known names to those (an agent whose
    observer is a `NonlinearGain` has no ``L1``, ``p1``).  An unknown name
    is listed with the close matches among the loop's names, and a name
    the definitions have but the loop does not take with the reason."""
    if not params:
        return
    known_bare, known = set(), set()
    absent = {}             # name the definitions have -> [(agent, why)]
    for agent, d in zip(names, definitions):
        for name in _names(d):
            key = f"{agent}_{name}"
            if available is not None and key not in available:
                absent.setdefault(name, []).append((agent, _why_absent(d,
                                                                       name)))
                continue
            known_bare.add(name)
            known.add(key)
        for name in _observer_only_names(d):
            absent.setdefault(name, []).append(
                (agent, "the loop runs without observers (use_ndo=False), "
                        "so no block reads it"))
    problems = []
    for key in params:
        if key in known or key in known_bare:
            continue
        agent = next((a for a in names if str(key).startswith(f"{a}_")),
                     None)
        bare = key[len(agent) + 1:] if agent is not None else key
        why = [(a, w) for a, w in absent.get(bare, [])
               if agent is None or a == agent]
        if why:
            reasons = "; ".join(f"agent {a}: {w}" for a, w in why)
            problems.append(f"{key!r} is not a parameter of this loop "
                            f"({reasons}); drop it")
            continue
        pool = (sorted(k for k in known if k.startswith(f"{agent}_"))
                if agent is not None else sorted(known | known_bare))
        close = difflib.get_close_matches(str(key), pool, n=3, cutoff=0.5)
        hint = (f"did you mean {' or '.join(repr(c) for c in close)}?"
                if close else "see `loop.params` for the names")
        problems.append(f"{key!r} is not a parameter of this loop; {hint}")
    problems += _both_given(known, known_bare, params)
    if problems:
        raise SettingsError(problems, header=(
            "`params`: the loop's parameters are its gains and model "
            f"parameters, per agent (``{sorted(known)[:4]} ...``, listed "
            "by `loop.params`) or for every agent by the bare name "
            f"({sorted(known_bare)}):"))


def check_names(known, params, where="the system"):
    """Refuse (one `SettingsError`) `params` names that are neither one of
    `known` (per-agent names ``A1_C1``, as a python-control system's
    ``params`` lists them) nor a bare name some of them end in, and a bare
    and a per-agent name given for one gain: `check_params` for a system
    whose network is not at hand (`masndo.analysis.linearize`)."""
    if not params:
        return
    import difflib
    known = set(known)
    bare = {k.split("_", 1)[1] for k in known if "_" in k}
    problems = []
    for key in params:
        if key in known or key in bare:
            continue
        near = difflib.get_close_matches(key, sorted(known | bare), n=3)
        problems.append(f"{key!r} is not a parameter of {where}" +
                        (f" (did you mean {near}?)" if near else ""))
    problems += _both_given(known, bare, params)
    if problems:
        raise SettingsError(problems, header=(
            f"`params`: the parameters of {where} are its blocks' "
            f"(`system.params`: {sorted(known)[:4]} ...), or a bare name "
            f"for every agent:"))


def _both_given(known, bare, params):
    """The problems of `params` that give a bare name and per-agent names
    (in `known`) for the same gain."""
    out = []
    for name in sorted(set(bare) & set(params)):
        both = sorted(k for k in params if k in known and
                      k.split("_", 1)[1] == name)
        if both:
            out.append(f"{name!r} (every agent) and {both} (one agent) are "
                       f"both given; give one of the two")
    return out


def _names(definition):
    return list(definition.gains()) + sorted(definition.model.parameters)


def _why_absent(definition, name):
    """Why a built loop's blocks do not take `name` of `definition`."""
    users = definition.gain_users.get(name)
    if users and all(b.startswith("ndo") for b in users):
        levels = ", ".join(sorted(b[3:] for b in users))
        return (f"its observer at level {levels} is a NonlinearGain, whose "
                f"P and L the blocks call instead of the linear gains "
                f"{name!r}")
    if name in definition.model.parameters:
        return ("its plant is swapped (an FMU or a system of its own), "
                f"so the model parameter {name!r} is not the loop's")
    return "no block of the built loop reads it"


def _observer_only_names(definition):
    """The gains the definition with observers has and this one (built
    with ``use_ndo=False``) has not."""
    if definition.use_ndo:
        return []
    full = definition.protocol.definition(definition.model, True,
                                          definition.saturated)
    return sorted(set(full.gains()) - set(definition.gains()))
