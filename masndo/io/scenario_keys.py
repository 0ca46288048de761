"""Every key of a scenario file: its table, type, default and rule.

`KEYS` is the one table of what a scenario file may hold.  The validator
(`masndo.io.scenario`) takes from it the keys each table accepts (a key
not listed is refused, with the closest listed ones) and the
``[simulation]`` defaults; the documentation's scenario-file page prints
it.  The rules are checked by the validator's code, each problem reported
at its key; the ``rule`` column says in words what that code refuses.
"""

from dataclasses import dataclass

from masndo.loop.graph import NAME_RULE
from masndo.loop.simulate import SIMULATION_DEFAULTS

__all__ = ["Key", "KEYS", "REQUIRED", "NO_DEFAULT", "Described", "TABLES",
           "keys_of", "defaults_of"]


class Described:
    """A default that is said in words, not a value the validator fills
    in (``Described("the model's")``)."""

    def __init__(self, text):
        self.text = text

    def __repr__(self):
        return self.text


#: the default of a key that must be given
REQUIRED = Described("required")
#: the default of an optional key whose absence means "not used"
NO_DEFAULT = Described("none")


@dataclass(frozen=True)
class Key:
    """One key of a scenario file.

    Attributes
    ----------
    table : str
        Where it goes, one of `TABLES` (``""`` the top level).
    name : str
    type : str
        Its TOML type, in words.
    default : object
        Its value when absent; `REQUIRED`, `NO_DEFAULT` or a `Described`
        default.
    rule : str
        What the validator refuses, in words.
    filled : bool
        Whether the validator fills `default` in when the key is absent
        (False: the entry point's own default applies, e.g.
        ``simulation.max_state`` is `SIMULATION_DEFAULTS`'s).
    """

    table: str
    name: str
    type: str
    default: object
    rule: str
    filled: bool = True


#: the tables, in the page's order, each with what it is
TABLES = {
    "": "the top level of the file",
    "leader": "`[leader]`: the virtual leader's signal y_r",
    "graph": "`[graph]`: the communication graph and the pinning",
    "graph.schedule": "`[[graph.schedule]]`: one graph of a switching "
                      "schedule",
    "simulation": "`[simulation]`: the run's settings",
    "sampling": "`[sampling]`: the sampled loop (absent: the continuous "
                "loop)",
    "communication": "`[communication]`: imperfect messages in the sampled "
                     "loop",
    "agents": "`[[agents]]`: one table per follower",
    "defaults": "`[defaults]`: what every agent takes unless its own table "
                "sets it (the keys of `[[agents]]` but `name` and `x0`)",
    "fmu": "an agent's `fmu` table: its plant as an FMU",
    "ndo": "one entry of an agent's `ndo` list: the level-q design "
           "function P^q = L x^q + p",
    "signal": "a signal given as a table instead of a list of terms",
    "term": "one sinusoid term of a signal: amplitude sin(frequency t + "
            "phase)",
}

_SIM = SIMULATION_DEFAULTS

KEYS = (
    Key("", "name", "string", Described("the file's stem"), "a string"),
    Key("", "description", "string", "", "a string"),
    Key("", "protocol", "string", "corrected",
        "a registered protocol: corrected, paper, leader_observer or one "
        "registered by the user"),
    Key("", "ndo", "boolean", True,
        "true or false (false: the observers estimate zero)"),
    Key("", "leader", "table", REQUIRED, "a table with `components`"),
    Key("", "graph", "table", REQUIRED,
        "a table with `adjacency` and `pinning`, or a `schedule`"),
    Key("", "simulation", "table", Described("the defaults below"), "a table"),
    Key("", "sampling", "table", NO_DEFAULT, "a table with `step`"),
    Key("", "communication", "table", NO_DEFAULT,
        "needs `[sampling]`"),
    Key("", "defaults", "table", Described("empty"), "a table of agent keys"),
    Key("", "agents", "array of tables", REQUIRED,
        "at least one agent; names different; every model with the same m"),

    Key("leader", "components", "array of signals", REQUIRED,
        "m signals, one per output of the agents' models; a signal is a "
        "list of terms or a `signal` table"),

    Key("graph", "adjacency", "N x N array of numbers", REQUIRED,
        "a_ij >= 0, zero diagonal, symmetric unless `directed`; every "
        "agent reached from a pinned one; not with `schedule`"),
    Key("graph", "pinning", "N numbers", REQUIRED,
        "h_i >= 0 and finite; at least one agent pinned (h_i > 0) in every "
        "connected part"),
    Key("graph", "names", "N strings", Described("the agents' names"),
        "the agents' names in order"),
    Key("graph", "directed", "boolean", False,
        "true: a_ij > 0 means agent i receives from agent j"),
    Key("graph", "schedule", "array of tables", NO_DEFAULT,
        "a switching graph: each entry a `graph.schedule` table, starts "
        "increasing from 0; replaces `adjacency` and `pinning`"),
    Key("graph", "period", "number (s)", NO_DEFAULT,
        "a switching graph only: the schedule repeats with this period"),
    Key("graph", "window", "number (s)", Described("the whole schedule"),
        "a switching graph only, > 0: the union of the graphs active over "
        "every window of this length must reach every agent from the "
        "leader"),

    Key("graph.schedule", "start", "number (s)", REQUIRED,
        "when this graph becomes active"),
    Key("graph.schedule", "adjacency", "N x N array of numbers", REQUIRED,
        "as `graph.adjacency`"),
    Key("graph.schedule", "pinning", "N numbers", REQUIRED,
        "as `graph.pinning`"),

    Key("simulation", "horizon", "number (s)", _SIM["horizon"], "> 0"),
    Key("simulation", "dt", "number (s)", _SIM["dt"],
        "the output step, > 0 and at most the horizon"),
    Key("simulation", "method", "string", _SIM["method"],
        "a method of scipy's solve_ivp"),
    Key("simulation", "rtol", "number", _SIM["rtol"], "> 0"),
    Key("simulation", "atol", "number", _SIM["atol"], "> 0"),
    Key("simulation", "t_after", "number (s)", _SIM["t_after"],
        "the start of the *_after metrics, >= 0 and below the horizon"),
    Key("simulation", "max_state", "number", _SIM["max_state"],
        "> 0: a state beyond it in magnitude ends the run (a blow-up)",
        filled=False),
    Key("simulation", "max_steps", "integer", Described("5,000 per simulated second"),
        "> 0: the watchdog's step budget", filled=False),

    Key("sampling", "step", "number (s)", REQUIRED,
        "the sample step h > 0; `simulation.dt` a multiple of it"),
    Key("sampling", "substeps", "integer", 1,
        ">= 1: RK4 steps per sample of the observers and of native and "
        "Model Exchange plants"),

    Key("communication", "delay", "integer or N x N array of integers", 0,
        "samples of delay per edge, >= 0, on the graph's edges"),
    Key("communication", "loss", "number", 0.0,
        "in [0, 1): the probability that one message on one edge is lost "
        "(the receiver holds the last value)"),
    Key("communication", "noise", "number", 0.0,
        ">= 0: the standard deviation of the additive noise on received "
        "messages"),
    Key("communication", "noise_bandwidth", "number (Hz)", NO_DEFAULT,
        "> 0 and at most the Nyquist frequency 1 / (2 h): band-limited "
        "noise (absent: white noise at the sample rate)"),
    Key("communication", "trigger", "number", NO_DEFAULT,
        ">= 0: event-triggered sending, the absolute threshold (absent: "
        "every sample is sent)"),
    Key("communication", "trigger_rel", "number", 0.0,
        ">= 0: the relative threshold, with `trigger`"),
    Key("communication", "seed", "integer", 0,
        ">= 0: the seed of the loss and noise draws"),

    Key("agents", "name", "string", Described("A<k> for the k-th agent"),
        f"an agent name ({NAME_RULE}); different for every agent"),
    Key("agents", "model", "string", REQUIRED,
        "a registered model (`masndo models`), here or in `[defaults]`"),
    Key("agents", "x0", "n*m numbers", REQUIRED,
        "the initial state, level by level: x^1_1..x^1_m, x^2_1, ..."),
    Key("agents", "C", "list of n gains", REQUIRED,
        "C^1..C^n, each a number, a length-m list or an m x m array; here "
        "or in `[defaults]`"),
    Key("agents", "tau", "number or n-1 numbers or length-m lists", 0.02,
        "> 0: the DSC filters' time constants, levels 1..n-1"),
    Key("agents", "ndo", "list of n `ndo` tables", Described("P^q = x^q"),
        "n tables {L, p}"),
    Key("agents", "disturbance", "n lists of m signals", Described("zero"),
        "level q, then component l"),
    Key("agents", "params", "table of numbers", Described("the model's"),
        "the model's parameter names only"),
    Key("agents", "Dhat0", "n*m numbers", Described("zero"),
        "the observers' initial estimates, levels 1..n"),
    Key("agents", "fmu", "string or `fmu` table", NO_DEFAULT,
        "the plant as an FMU: a path relative to the file, or a table"),
    Key("agents", "u_max", "number or s numbers", NO_DEFAULT,
        "each > 0 (inf: that channel unbounded): input saturation "
        "|u_k| <= u_max"),
    Key("agents", "gains", "table", Described("the protocol's"),
        "a protocol's own gains (e.g. leader_observer's mu), each of the "
        "shape and rule the protocol declares"),

    Key("fmu", "path", "string", REQUIRED,
        "the .fmu file, relative to the scenario file"),
    Key("fmu", "interface", "string", "model-exchange",
        "model-exchange, or co-simulation (needs `[sampling]`)"),
    Key("fmu", "start_values", "table of numbers", Described("empty"),
        "{variable name = value}, finite numbers; the co-simulation "
        "interface only"),

    Key("ndo", "L", "number, length-m list or m x m array", REQUIRED,
        "the observer gain L"),
    Key("ndo", "p", "number or length-m list", 0.0, "the offset p"),

    Key("signal", "offset", "number", 0.0, "added to the terms"),
    Key("signal", "terms", "list of terms", Described("none (zero)"), "`term` tables"),

    Key("term", "amplitude", "number", REQUIRED, "a number"),
    Key("term", "frequency", "number (rad/s)", REQUIRED, "a number"),
    Key("term", "phase", "number (rad)", 0.0, "a number"),
    Key("term", "basis", "string", "sin", "sin or cos"),
)


def keys_of(table):
    """The names of the keys `table` accepts, in `KEYS`'s order."""
    if table not in TABLES:
        raise KeyError(table)
    if table == "defaults":
        return tuple(k.name for k in KEYS if k.table == "agents"
                     and k.name not in ("name", "x0"))
    return tuple(k.name for k in KEYS if k.table == table)


def defaults_of(table):
    """``{name: default}`` of the keys of `table` whose default the
    validator fills in when they are absent."""
    return {k.name: k.default for k in KEYS if k.table == table and
            k.filled and not isinstance(k.default, Described)}
