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

import numpy as np

from masndo.blocks.gains import as_matrix, as_vector
from masndo.errors import SettingsError

__all__ = ["default_values", "agent_values", "flat_values", "entry_value",
           "check_params",
           "parameter_names", "coerce_gain"]


def default_values(protocol, agent):
    """``{name: value}`` of a resolved `masndo.Agent`: the protocol's
    gains (`Protocol.gain_values`) and the model's parameters."""
    vals = dict(protocol.gain_values(agent))
    vals.update(agent.model.parameter_values(agent.params))
    return vals


def coerce_gain(definition, name, value, where):
    """`value` as the gain `name` of `definition` takes it (shape of its
    symbols; ``C*`` symmetric positive definite, ``tau*`` positive)."""
    G = definition.gains()[name]
    m = G.rows
    if isinstance(definition.symbols.info[G[0]].index, tuple):   # (m, m)
        return as_matrix(value, m, where, positive_definite=name.startswith("C"))
    return as_vector(value, m, where, positive=name.startswith("tau"))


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
                problems.append(str(err))
            continue
        try:
            v = float(v)
        except (TypeError, ValueError):
            problems.append(f"{where} must be a number, got {v!r}")
            continue
        if not np.isfinite(v):
            problems.append(f"{where} must be finite, got {v}")
            continue
        out[name] = v
    if problems:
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
        for name in list(d.gains()) + sorted(d.model.parameters):
            out.append(f"{agent}_{name}")
    return out


def check_params(names, definitions, params, available=None):
    """Refuse, with every problem in one `SettingsError`, a `params` dict
    with names no agent has, or a bare and a per-agent name for the same
    gain.  `available`, the per-agent names a built loop's blocks take
    (``loop.params``), narrows the known names to those (an agent whose
    observer is a `NonlinearGain` has no ``L1``, ``p1``)."""
    if not params:
        return
    known_bare = set()
    known = set()
    for agent, d in zip(names, definitions):
        for name in list(d.gains()) + sorted(d.model.parameters):
            key = f"{agent}_{name}"
            if available is not None and key not in available:
                continue
            known_bare.add(name)
            known.add(key)
    problems = []
    for key in params:
        if key not in known and key not in known_bare:
            problems.append(f"{key!r} is not a parameter of this loop")
    for bare in known_bare & set(params):
        both = sorted(k for k in params if k in known and
                      k.split("_", 1)[1] == bare)
        if both:
            problems.append(f"{bare!r} (every agent) and {both} (one agent) "
                            f"are both given; give one of the two")
    if problems:
        raise SettingsError(problems, header=(
            "`params`: the loop's parameters are its gains and model "
            f"parameters, per agent (``{sorted(known)[:4]} ...``, listed "
            "by `loop.params`) or for every agent by the bare name "
            f"({sorted(known_bare)}):"))
