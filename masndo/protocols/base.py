"""A control protocol, defined once in SymPy, as models are.

A protocol is what every follower runs beside its plant: the observers,
the DSC filters, the virtual and final laws, the consensus error, the
tracking monitor and the message its neighbours read.  It is written once,
as a list of `Block` objects whose outputs and state derivatives are SymPy
expressions of one agent's symbols (`AgentSymbols`), with the paper's
equation numbers beside each block.  Everything numerical is generated
from that one definition:

* the python-control blocks of the interconnect (one `NonlinearIOSystem`
  per block, named as the block: ``A1_ndo1``, ``A1_law2``, ...), their
  exact Jacobians and their python-control parameters (`masndo.blocks.generated`);
* the fused loop's compiled kernels (`masndo.fast.compiled`);
* the C code of the exported controller and network FMUs (`masndo.fmu`).

What an agent may read (the symbols of `AgentSymbols`):

``a.x(q)``, ``a.u``
    its plant's states x^q (the model's own symbols) and input u;
``a.signal(name)``
    a signal of its own bus, published by one of its blocks (or the plant:
    ``x1 .. xn``, ``D1 .. Dn``);
``a.state(name)``
    the state of the block being written (``eta1``, ``abar1``);
``a.neighbours(name)``
    ``sum_j a_ij name_j``, the weighted sum of a message over its
    neighbours (``name`` in `Protocol.messages`); the graph coupling itself
    (which j, which a_ij) stays outside the definition: a sparse operator
    in the fused kernels, one input per neighbour in the interconnect;
``a.leader(name)``
    ``yr``, ``dyr`` or ``ddyr``, the leader's output and its derivatives;
    ``a.leader("v0", size)``: the state of the leader's exosystem (a
    protocol bound to its leader, `Protocol.for_leader`;
    `masndo.blocks.sources.exosystem`);
``a.deg``, ``a.h``, ``a.b``
    its weighted degree ``d_i = sum_j a_ij``, its pinning ``h_i``, and
    ``b_i = d_i + h_i``; numbers in the interconnect (a leader input whose
    term vanishes at ``h_i = 0`` is not read), arrays in the kernels;
``a.gain(name, shape, rule=None)``
    a designed gain (``C1``, ``tau1``, ``L1``, ``p1``): parameter symbols
    whose values come from the agent's `masndo.Agent` and can be changed
    through python-control's ``params`` without rebuilding; ``rule``
    (``"spd"``: symmetric positive definite, ``"positive"``: every entry
    > 0) is checked on every value given;
``a.F(q)``, ``a.G(q)``, ``a.solve_G(q, r)``
    the model's nominal functions (with its parameter symbols) and
    ``(G^q)^{-1} r`` (``(G^n)^+ r`` at q = n).

A protocol is registered by name (`register`, `get_protocol`); the
shipped ones are ``corrected`` and ``paper`` (``docs/theory.md``).
"""

from __future__ import annotations

import dataclasses
import functools
import re
from collections.abc import Iterable
from typing import TYPE_CHECKING, Any, Self

import sympy as sp

from masndo.errors import ProtocolError

if TYPE_CHECKING:                                   # pragma: no cover
    import numpy as np
    import numpy.typing as npt

    from masndo.blocks.sources import SumOfSinusoids
    from masndo.loop.network import Agent
    from masndo.models.base import StrictFeedbackModel

__all__ = ["AgentSymbols", "Block", "Protocol", "AgentDefinition",
           "LEADER_SIGNALS", "PLANT_SIGNALS", "register", "get_protocol",
           "PROTOCOLS", "parameter_entries", "GAIN_RULES"]

#: Signals published by the leader: y_r and its derivatives (m entries
#: each), then its exosystem's state ``v0``
#: (`masndo.blocks.sources.exosystem`; published only when a protocol reads
#: it).
LEADER_SIGNALS = ("yr", "dyr", "ddyr", "v0")

#: The plant's published signals, as functions of (n): every level's
#: state ``x{q}`` and compound disturbance ``D{q}``.
PLANT_SIGNALS = ("x", "D")

#: The constraints a gain may declare (`AgentSymbols.gain`): ``"spd"``
#: symmetric positive definite (an (m, m) gain), ``"positive"`` every entry
#: > 0, ``"bound"`` every entry > 0 or ``inf`` (a bound; ``inf`` is held as
#: the largest float, the input saturation's ``umax``), None nothing.
GAIN_RULES = (None, "spd", "positive", "bound")

_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9]*$")

#: Functions a protocol may not use: they switch, and the generated
#: controllers have no event handling (the plant models' are handled as
#: events, `masndo.models.events`).  The one switching function in a
#: definition is the input saturation the generator adds itself for an
#: agent with `u_max` (`AgentDefinition._saturate`,
#: `masndo.protocols.saturation`): Lipschitz-continuous, no reset, so the
#: solvers' step control copes and its instants need no event location;
#: a protocol's own blocks may not use it either.
_NONSMOOTH = (sp.Abs, sp.Min, sp.Max, sp.sign, sp.Piecewise, sp.Heaviside,
              sp.floor, sp.ceiling, sp.frac)


def _vector(prefix, size):
    return sp.Matrix([sp.Symbol(f"{prefix}_{l}", real=True)
                      for l in range(size)])


@dataclasses.dataclass(frozen=True)
class SymbolInfo:
    """What one symbol of an agent's definition stands for.

    ``kind`` is one of ``"plant"`` (x^q, an own signal published by the
    plant), ``"own"`` (a signal of the agent's bus), ``"state"`` (a block's
    state), ``"neighbours"`` (the aggregate ``sum_j a_ij sig_j``),
    ``"leader"``, ``"graph"`` (``deg``, ``h``), ``"gain"`` (an entry of a
    designed gain) or ``"model"`` (a model parameter).  ``signal`` is the
    signal's or gain's name, ``index`` the entry (an int, or a (row, col)
    pair for a matrix gain; None for scalars).
    """

    kind: str
    signal: str
    index: object = None


class AgentSymbols:
    """The symbols one agent's protocol is written in.

    A protocol's `Protocol.blocks` receives one, ``a``, and writes every
    expression in its symbols (the module docstring lists what an agent
    may read).  Each symbol it hands out is recorded in `info`.

    Parameters
    ----------
    model : StrictFeedbackModel
        The agent's model (its ``n, m, s``, ``F``, ``G`` and parameters).
    messages : iterable of str
        The signals the protocol lets neighbours read.

    Attributes
    ----------
    model : StrictFeedbackModel
    n, m, s : int
        The model's order, outputs and inputs.
    messages : tuple of str
    u : sympy.Matrix
        The plant input's symbols, (s, 1).
    deg, h : sympy.Symbol
        The weighted degree ``d_i`` and the pinning ``h_i``.
    b : sympy.Expr
        ``deg + h``.
    info : dict
        ``{symbol: SymbolInfo}``: what each symbol handed out stands for
        (its kind, signal or gain name and entry).

    Raises
    ------
    ProtocolError
        `signal`, `state`, `neighbours`, `leader`: a name that is not
        letters and digits starting with a letter, or a signal asked for
        with two sizes; `neighbours`: a name not in `messages`; `leader`:
        a name not in `LEADER_SIGNALS`, or ``"v0"`` without its size;
        `gain`: a bad name, a rule not in `GAIN_RULES`, ``"spd"`` for a
        shape that is not square, or a gain declared again with another
        shape or rule.
    ModelError
        `F`, `G`, `solve_G`: if the model's `equations` do not give a
        valid strict-feedback definition.
    KeyError
        `gain_rule`: for a gain not declared (by `gain`).
    IndexError
        `x`, `F`, `G`, `solve_G`: for a level q > n.

    Examples
    --------
    >>> from masndo.models import get_model
    >>> from masndo.protocols import AgentSymbols
    >>> a = AgentSymbols(get_model("paper"), messages=("x1", "v"))
    >>> a.n, a.m, a.s
    (2, 2, 2)
    >>> a.x(1).T
    Matrix([[x1_0, x1_1]])
    >>> a.neighbours("v").T
    Matrix([[nbr_v_0, nbr_v_1]])
    >>> a.gain("C1", (a.m, a.m), rule="spd")
    Matrix([
    [gain_C1_0_0, gain_C1_0_1],
    [gain_C1_1_0, gain_C1_1_1]])
    >>> a.b
    graph_deg + graph_h
    >>> a.info[a.x(2)[1]]
    SymbolInfo(kind='plant', signal='x2', index=1)
    >>> a.neighbours("w")
    Traceback (most recent call last):
    ...
    masndo.errors.ProtocolError: `a.neighbours('w')`: 'w' is not one of the
    protocol's messages ['x1', 'v']; add it to `messages`
    """

    def __init__(self, model: StrictFeedbackModel,
                 messages: Iterable[str] = ()) -> None:
        self.model = model
        self.n, self.m, self.s = model.n, model.m, model.s
        self.messages = tuple(messages)
        self.info: dict[sp.Symbol, SymbolInfo] = {}
        self._signals: dict[Any, sp.Matrix] = {}
        self._gains: dict[str, sp.Matrix] = {}
        self._gain_rules: dict[str, str | None] = {}
        x, u, _, p = model.symbols
        self._x = list(x)
        self.u = sp.Matrix(u)
        for q, xq in enumerate(self._x, start=1):
            for l, sym in enumerate(xq):
                self.info[sym] = SymbolInfo("plant", f"x{q}", l)
            self._signals[f"x{q}"] = xq
        for k, sym in enumerate(self.u):
            self.info[sym] = SymbolInfo("own", "u", k)
        self._signals["u"] = self.u
        for name, sym in p.items():
            self.info[sym] = SymbolInfo("model", name)
        self.deg = sp.Symbol("graph_deg", real=True, nonnegative=True)
        self.h = sp.Symbol("graph_h", real=True, nonnegative=True)
        self.info[self.deg] = SymbolInfo("graph", "deg")
        self.info[self.h] = SymbolInfo("graph", "h")
        self.b = self.deg + self.h

    # -- signals -----------------------------------------------------------

    def x(self, q: int) -> sp.Matrix:
        """The plant's level-q states x^q, an (m, 1) Matrix."""
        return self._x[q - 1]

    def xbar(self, q: int) -> sp.Matrix:
        """x^1 .. x^q stacked, a (q m, 1) Matrix."""
        return sp.Matrix.vstack(*self._x[:q])

    def signal(self, name: str, size: int | None = None) -> sp.Matrix:
        """The symbols of the agent's own bus signal `name` (size m by
        default; ``u`` has s)."""
        return self._vec("own", name, name, size)

    def state(self, name: str, size: int | None = None) -> sp.Matrix:
        """The symbols of a block state `name` (size m by default)."""
        return self._vec("state", name, f"state_{name}", size)

    def neighbours(self, name: str,
                   size: int | None = None) -> sp.Matrix:
        """``sum_j a_ij name_j``: the weighted sum of the neighbours'
        message `name` (one of the protocol's `messages`)."""
        if name not in self.messages:
            raise ProtocolError(
                f"`a.neighbours({name!r})`: {name!r} is not one of the "
                f"protocol's messages {list(self.messages)}; add it to "
                f"`messages`")
        return self._vec("neighbours", name, f"nbr_{name}", size)

    def leader(self, name: str, size: int | None = None) -> sp.Matrix:
        """The leader's ``yr``, ``dyr`` or ``ddyr``, an (m, 1) Matrix, or
        its exosystem state ``v0`` of `size` entries (the exosystem's
        order, which the protocol knows from `Protocol.for_leader`)."""
        if name not in LEADER_SIGNALS:
            raise ProtocolError(f"`a.leader({name!r})`: the leader publishes "
                                f"{list(LEADER_SIGNALS)}")
        if name == "v0":
            if size is None:
                raise ProtocolError("`a.leader('v0', size)`: give the size "
                                    "of the leader's exosystem state")
            return self._vec("leader", name, f"leader_{name}", size)
        return self._vec("leader", name, f"leader_{name}", self.m)

    def _vec(self, kind, name, prefix, size):
        if not _NAME.match(name):
            raise ProtocolError(f"signal name {name!r} must be letters and "
                                f"digits, starting with a letter")
        key = (kind, name)
        if key in self._signals:
            vec = self._signals[key]
            if size is not None and vec.rows != size:
                raise ProtocolError(f"{kind} signal {name!r} used with sizes "
                                    f"{vec.rows} and {size}")
            return vec
        if kind == "own" and name in self._signals:      # x1.., u
            return self._signals[name]
        size = self.m if size is None else int(size)
        vec = _vector(prefix, size)
        for l, sym in enumerate(vec):
            self.info[sym] = SymbolInfo(kind, name, l)
        self._signals[key] = vec
        return vec

    # -- gains and the model ---------------------------------------------

    def gain(self, name: str, shape: Iterable[int],
             rule: str | None = None) -> sp.Matrix:
        """A designed gain's symbols: ``shape`` ``(m, m)`` gives a Matrix
        of ``name_r_c``, ``(m,)`` a column of ``name_r``.  Its value per
        agent is the `Protocol.gain_values` entry of that name.  ``rule``
        (one of `GAIN_RULES`) is the constraint every value given through
        ``params`` must meet: ``"spd"`` symmetric positive definite (a
        square matrix gain), ``"positive"`` every entry > 0, ``"bound"``
        every entry > 0 or inf (held as the largest float), None none."""
        if not _NAME.match(name):
            raise ProtocolError(f"gain name {name!r} must be letters and "
                                f"digits, starting with a letter")
        shape = tuple(shape)
        if rule not in GAIN_RULES:
            raise ProtocolError(f"gain {name!r}: rule {rule!r} is not one "
                                f"of {list(GAIN_RULES)}")
        if rule == "spd" and (len(shape) != 2 or shape[0] != shape[1]):
            raise ProtocolError(f"gain {name!r}: rule 'spd' needs a square "
                                f"(m, m) shape, got {shape}; use 'positive' "
                                f"for a vector gain")
        if name in self._gains:
            G = self._gains[name]
            if G.shape != (shape if len(shape) == 2 else (shape[0], 1)):
                raise ProtocolError(f"gain {name!r} used with two shapes")
            if rule is None:            # the symbols again, as declared
                return G
            if self._gain_rules[name] is None:
                self._gain_rules[name] = rule
            elif self._gain_rules[name] != rule:
                raise ProtocolError(
                    f"gain {name!r} declared with two rules "
                    f"({self._gain_rules[name]!r} and {rule!r}); declare "
                    f"it with one")
            return G
        self._gain_rules[name] = rule
        if len(shape) == 2:
            G = sp.Matrix(shape[0], shape[1], lambda r, c: sp.Symbol(
                f"gain_{name}_{r}_{c}", real=True))
            for r in range(shape[0]):
                for c in range(shape[1]):
                    self.info[G[r, c]] = SymbolInfo("gain", name, (r, c))
        else:
            G = sp.Matrix([sp.Symbol(f"gain_{name}_{r}", real=True)
                           for r in range(shape[0])])
            for r in range(shape[0]):
                self.info[G[r]] = SymbolInfo("gain", name, r)
        self._gains[name] = G
        return G

    @property
    def gains(self) -> dict[str, sp.Matrix]:
        """``{name: Matrix of symbols}`` of every gain used so far."""
        return dict(self._gains)

    def gain_rule(self, name: str) -> str | None:
        """The rule gain `name` was declared with (`GAIN_RULES`)."""
        return self._gain_rules[name]

    def F(self, q: int) -> sp.Matrix:
        """The model's nominal ``F^q(xbar^q)``, (m, 1)."""
        return self.model.symbolic["F"][q - 1]

    def G(self, q: int) -> sp.Matrix:
        """The model's ``G^q(xbar^q)``, (m, m), or (m, s) at q = n."""
        return self.model.symbolic["G"][q - 1]

    def solve_G(self, q: int, rhs: Any) -> sp.Matrix:
        """``(G^q)^{-1} rhs`` (q < n) or ``(G^n)^+ rhs`` with ``G^+ = G^T
        (G G^T)^{-1}`` (q = n), symbolically (LU, for the small m of
        these models); a constant G gives exact numbers."""
        G = self.G(q)
        rhs = sp.Matrix(rhs)
        if G.rows == G.cols:
            if G == sp.eye(G.rows):
                return rhs
            return _simplify(G.LUsolve(rhs))
        GGt = G * G.T
        return _simplify(G.T * GGt.LUsolve(rhs))

    def D(self, q: int) -> sp.Matrix:
        """The plant's compound disturbance ``D^q`` (signal ``D{q}``)."""
        return self._vec("own", f"D{q}", f"D{q}", self.m)


def _simplify(expr):
    """Cheap simplification of a solve's result: constant entries
    evaluated, nothing expensive."""
    return expr.applyfunc(lambda e: sp.nsimplify(e) if e.is_number else e)


@dataclasses.dataclass
class Block:
    """One block of an agent's controller: a python-control system.

    Parameters
    ----------
    name : str
        The block's name (``ndo1``, ``filter1``, ``law1``, ``consensus``,
        ``message``, ``monitor``); the interconnect names the system
        ``<agent>_<name>``.
    inputs : sequence of Matrix
        What the block reads, in order: vectors of `AgentSymbols` (own
        signals, plant states, neighbours' aggregates, leader signals).
    outputs : dict
        ``{signal name: (k, 1) Matrix}``, the signals it publishes.
    states : dict, optional
        ``{state name: (symbols, derivative)}``: the state vector (from
        ``a.state(name)``) and its time derivative.
    initial : dict, optional
        ``{state name: expression}``: the state's value at t = 0, an
        expression of the agent's signals at t = 0 (evaluated in block
        order, so a filter can start at its own input, ``abar(0) =
        alpha(0)``); zeros for a state not given.
    equations : str
        The paper's equation numbers (``"Eqs. (9)-(10)"``), for reports.

    Examples
    --------
    The tracking monitor and a first-order filter, as `DSCProtocol`
    writes them:

    >>> from masndo.models import get_model
    >>> from masndo.protocols import AgentSymbols, Block
    >>> a = AgentSymbols(get_model("paper"))
    >>> x1, yr = a.x(1), a.leader("yr")
    >>> monitor = Block("monitor", [x1, yr], {"e": x1 - yr})
    >>> monitor.outputs["e"].T
    Matrix([[-leader_yr_0 + x1_0, -leader_yr_1 + x1_1]])
    >>> monitor.input_symbols()
    [x1_0, x1_1, leader_yr_0, leader_yr_1]
    >>> alpha, abar = a.signal("alpha1"), a.state("abar1")
    >>> dabar = (alpha - abar) / 0.02
    >>> f = Block("filter1", [alpha], {"abar1": abar},
    ...           states={"abar1": (abar, dabar)},
    ...           initial={"abar1": alpha}, equations="Eq. (5)")
    >>> f.state_names, f.state_symbols()
    (['abar1'], [state_abar1_0, state_abar1_1])
    """

    name: str
    inputs: list[sp.Matrix]
    outputs: dict[str, sp.Matrix]
    states: dict[str, tuple[sp.Matrix, sp.Matrix]] = dataclasses.field(
        default_factory=dict)
    initial: dict[str, sp.Matrix] = dataclasses.field(default_factory=dict)
    equations: str = ""

    @property
    def state_names(self) -> list[str]:
        """The names of the block's states, in order."""
        return list(self.states)

    def state_symbols(self) -> list[sp.Symbol]:
        """Every state symbol of the block, in state order."""
        return [s for syms, _ in self.states.values() for s in syms]

    def input_symbols(self) -> list[sp.Symbol]:
        """Every input symbol, in input order."""
        return [s for vec in self.inputs for s in vec]


class Protocol:
    """Abstract base of a protocol: subclass it, set `name`, `messages`,
    `description` and implement `blocks`.

    Its class attributes say what it is; `register` and `get_protocol`
    instantiate a protocol class with no arguments.  `register` makes it
    known by its name, `definition` turns its blocks into the validated
    `AgentDefinition` of one agent.

    Attributes
    ----------
    name : str
        The registry key (``corrected``).
    messages : tuple of str
        The own signals a neighbour reads (``("x1", "v")``).
    description : str
        One line, for listings.

    Raises
    ------
    ProtocolError
        `definition`: if the blocks are not a valid controller for the
        model, with every problem listed (`AgentDefinition`; e.g. a model
        parameter named as a gain, a switching function, or with
        `saturate` a model parameter ``umax``), or if `blocks` reads a
        signal the `AgentSymbols` refuse (a neighbours' message not in
        `messages`).
    ModelError
        `definition`: if the model's `equations` do not give a valid
        strict-feedback definition.
    NotImplementedError
        `blocks` (and so `definition`) of a subclass that does not
        implement it.

    Examples
    --------
    A protocol of one block, a static consensus law with a gain ``k``
    (``outputs`` is narrowed to the signals it publishes):

    >>> import sympy as sp
    >>> from masndo.models import get_model
    >>> from masndo.protocols import Block, Protocol
    >>> class Static(Protocol):
    ...     name = "static"
    ...     messages = ("x1",)
    ...     description = "a static consensus law (an example)"
    ...
    ...     def blocks(self, a, use_ndo=True):
    ...         x1, x2 = a.x(1), a.x(2)
    ...         nbr, yr = a.neighbours("x1"), a.leader("yr")
    ...         k = a.gain("k", (a.m,), rule="positive")
    ...         z1 = a.b * x1 - nbr - a.h * yr
    ...         u = sp.Matrix([-k[l] * z1[l] - x2[l] for l in range(a.m)])
    ...         return [Block("law", [x1, x2, nbr, yr], {"u": u})]
    ...
    ...     def outputs(self, n, m, s):
    ...         return [("y", "x1", m), ("u", "u", s)]
    >>> d = Static().definition(get_model("paper"))
    >>> d.protocol, d.publisher["u"]
    (<Static 'static'>, 'law')
    >>> d.order, sorted(d.gains())
    ([('law', 'u')], ['k'])

    The shipped protocols:

    >>> from masndo.protocols import get_protocol
    >>> p = get_protocol("corrected")
    >>> p.name, p.messages
    ('corrected', ('x1', 'v'))
    >>> [label for label, _, _ in p.outputs(2, 2, 2)]
    ['y', 'x1', 'x2', 'u', 'Dhat1', 'Dhat2', 'D1', 'D2', 'z1', 'e',
     'alpha1', 'z2']
    """

    name: str | None = None
    messages: tuple[str, ...] = ()
    description: str = ""

    def blocks(self, a: AgentSymbols, use_ndo: bool = True) -> list[Block]:
        """The agent's blocks, a list of `Block`, written in the symbols of
        ``a`` (an `AgentSymbols`).  With ``use_ndo=False`` the observers
        estimate zero (blocks ``ndo{q}`` publishing ``Dhat{q} = 0``)."""
        raise NotImplementedError

    def outputs(self, n: int, m: int,
                s: int) -> list[tuple[str, str, int]]:
        """The closed loop's outputs of one agent, in order: a list of
        ``(label, signal, size)`` (the closed-loop label ``A1_label[k]``
        reads the agent's bus signal ``signal``).  Every path (interconnect,
        fused, FMU) uses this one layout."""
        return ([("y", "x1", m)] + [(f"x{q}", f"x{q}", m)
                                    for q in range(1, n + 1)] +
                [("u", "u", s)] +
                [(f"Dhat{q}", f"Dhat{q}", m) for q in range(1, n + 1)] +
                [(f"D{q}", f"D{q}", m) for q in range(1, n + 1)] +
                [("z1", "z1", m), ("e", "e", m)] +
                [(f"alpha{q}", f"alpha{q}", m) for q in range(1, n)] +
                [(f"z{q}", f"z{q}", m) for q in range(2, n + 1)])

    def gain_values(self, agent: Agent) -> dict[str, npt.NDArray[np.float64]]:
        """``{gain name: array}`` for a resolved `masndo.Agent` (its
        ``C``, ``tau`` and linear NDO gains), the values of the gains the
        definition uses: ``C{q}`` (m, m), ``tau{q}`` (m,), ``L{q}`` (m, m),
        ``p{q}`` (m,).  A protocol with other gains overrides it."""
        import numpy as np
        # resolved (`Agent.resolved`): a model instance; C, tau and ndo
        # one entry per level
        resolved: Any = agent
        out: dict[str, npt.NDArray[np.float64]] = {}
        n = resolved.model.n
        for q in range(1, n + 1):
            out[f"C{q}"] = np.asarray(resolved.C[q - 1], dtype=float)
        for q in range(1, n):
            out[f"tau{q}"] = np.asarray(resolved.tau[q - 1], dtype=float)
        for q, g in enumerate(resolved.ndo or [], start=1):
            if hasattr(g, "L_matrix"):
                out[f"L{q}"] = np.asarray(g.L_matrix, dtype=float)
                out[f"p{q}"] = np.asarray(g.p, dtype=float)
        return out

    def for_leader(self, leader: Iterable[SumOfSinusoids]) -> Self:
        """The protocol as run with `leader` (its m `SumOfSinusoids`); a
        `masndo.Network` calls it once.  This one is the same for every
        leader (returns itself); a protocol whose blocks depend on the
        leader (its exosystem, ``leader_observer``) returns a copy bound to
        it, which compares equal (and hashes equal) to every copy bound to
        the same exosystem: the definitions' cache keys on the protocol."""
        return self

    def definition(self, model: StrictFeedbackModel, use_ndo: bool = True,
                   saturate: bool = False) -> AgentDefinition:
        """The validated `AgentDefinition` of an agent of `model` (cached
        per protocol, model, `use_ndo` and `saturate`: the final ``u``
        saturated at the gain ``umax``, `masndo.protocols.saturation`)."""
        return _definition(self, model, bool(use_ndo), bool(saturate))

    def __repr__(self):
        return f"<{type(self).__name__} {self.name!r}>"


@functools.lru_cache(maxsize=64)
def _definition(protocol, model, use_ndo, saturate=False):
    return AgentDefinition(protocol, model, use_ndo, saturate)


class AgentDefinition:
    """One agent's controller: the `Block` list of a protocol for a model,
    validated, with its signals resolved.

    `Protocol.definition` builds (and caches) it; every generated path
    (python-control blocks, fused kernels, FMU C code) starts from it.

    Parameters
    ----------
    protocol : Protocol
        The protocol whose `Protocol.blocks` make the controller.
    model : StrictFeedbackModel
        The agent's model.
    use_ndo : bool, optional
        With the observers (True, the default), or with blocks ``ndo{q}``
        that estimate zero.
    saturate : bool, optional
        Saturate the published ``u`` at the gain ``umax`` (an agent with
        `masndo.Agent.u_max`); False by default.

    Attributes
    ----------
    protocol : Protocol
    model : StrictFeedbackModel
    use_ndo : bool
    saturated : bool
        The block publishing ``u`` has it saturated entry by entry at the
        gain ``umax`` (``|u_k| <= umax_k``, `masndo.protocols.saturation`):
        the one switching function in a definition, added here, after the
        protocol's own blocks are checked smooth.
    symbols : AgentSymbols
    blocks : list of Block
    publisher : dict
        ``{signal: block name}`` for every own signal (``"plant"`` for
        x^q and D^q).
    order : list of (block name, signal)
        The block outputs in an order in which each is computed after what
        it reads (the static part of the controller, for generated
        straight-line code).

    Raises
    ------
    ProtocolError
        The blocks are not a valid controller for `model`, with every
        problem listed: a block name used twice, a signal published twice
        or read but published by no block, an expression reading a signal
        that is not among its block's inputs or states, sizes that
        disagree (``u`` must have the model's s entries), a switching
        function (``Abs``, ``Min``, ``Piecewise`` ...), a model parameter
        with the name of a gain, a message that no block publishes; then
        an algebraic loop among the blocks, or a message that depends on
        the neighbours' messages.  With `saturate`, a gain or a model
        parameter named ``umax``.  Also whatever `Protocol.blocks` raises
        (the unbound ``leader_observer``).

    Examples
    --------
    >>> from masndo.models import get_model
    >>> from masndo.protocols import AgentDefinition, get_protocol
    >>> d = AgentDefinition(get_protocol("paper"), get_model("paper"))
    >>> [b.name for b in d.blocks]
    ['consensus', 'monitor', 'ndo1', 'ndo2', 'law1', 'filter1', 'law2']
    >>> d.order[:3]
    [('consensus', 'z1'), ('monitor', 'e'), ('ndo1', 'Dhat1')]
    >>> d.publisher["u"], d.publisher["x1"]
    ('law2', 'plant')
    >>> sorted(d.gains())
    ['C1', 'C2', 'Dhat01', 'Dhat02', 'L1', 'L2', 'p1', 'p2', 'tau1']
    >>> sat = AgentDefinition(get_protocol("paper"), get_model("paper"),
    ...                       saturate=True)
    >>> sat.saturated, sat.gain_rule("umax")
    (True, 'bound')
    """

    def __init__(self, protocol: Protocol, model: StrictFeedbackModel,
                 use_ndo: bool = True, saturate: bool = False) -> None:
        self.protocol, self.model, self.use_ndo = protocol, model, use_ndo
        self.saturated = bool(saturate)
        a = AgentSymbols(model, protocol.messages)
        self.symbols = a
        blocks = list(protocol.blocks(a, use_ndo=use_ndo))
        self.blocks = blocks
        self._validate()
        if self.saturated:
            self._saturate()

    def _saturate(self):
        """Wrap the published ``u`` in `Saturation` at the gain ``umax``
        ((s,), rule ``"bound"``).  The protocol's blocks were checked
        smooth (`_NONSMOOTH`) before: the saturation keeps the right-hand
        side Lipschitz-continuous (no reset), so it needs no event
        handling, and its instants are not located as events."""
        from masndo.protocols import saturation as _sat
        a = self.symbols
        _, _, _, model_p = self.model.symbols
        problems = []
        if _sat.GAIN in a.gains:
            problems.append(f"the protocol has a gain {_sat.GAIN!r}, the "
                            f"name of the input saturation's bound; rename "
                            f"the gain")
        if _sat.GAIN in model_p:
            problems.append(f"model {self.model.name!r} has a parameter "
                            f"{_sat.GAIN!r}, the name of the input "
                            f"saturation's bound; rename the parameter")
        if problems:
            raise ProtocolError(problems, header=f"protocol "
                                f"{self.protocol.name!r} for model "
                                f"{self.model.name!r} with `u_max`:")
        bound = a.gain(_sat.GAIN, (self.s,), rule="bound")
        name = self.publisher["u"]
        k = next(i for i, b in enumerate(self.blocks) if b.name == name)
        b = self.blocks[k]
        outputs = dict(b.outputs)
        outputs["u"] = _sat.saturate(outputs["u"], bound)
        self.blocks[k] = dataclasses.replace(b, outputs=outputs)

    @property
    def n(self) -> int:
        """The model's order n."""
        return self.model.n

    @property
    def m(self) -> int:
        """The model's number of outputs m."""
        return self.model.m

    @property
    def s(self) -> int:
        """The model's number of inputs s."""
        return self.model.s

    def block(self, name: str) -> Block:
        """The block named `name` (`KeyError` if there is none)."""
        for b in self.blocks:
            if b.name == name:
                return b
        raise KeyError(name)

    def gains(self) -> dict[str, sp.Matrix]:
        """``{gain name: Matrix of symbols}`` the blocks use."""
        return self.symbols.gains

    def _validate(self):
        a, problems = self.symbols, []
        pub = {f"x{q}": "plant" for q in range(1, a.n + 1)}
        pub.update({f"D{q}": "plant" for q in range(1, a.n + 1)})
        names = set()
        for b in self.blocks:
            if b.name in names or b.name == "plant":
                problems.append(f"block name {b.name!r} is used twice (or "
                                f"is the plant's)")
            names.add(b.name)
            for sig in b.outputs:
                if sig in pub:
                    problems.append(f"signal {sig!r} is published by both "
                                    f"{pub[sig]!r} and {b.name!r}")
                pub[sig] = b.name
        self.publisher = pub
        problems += self._size_problems()
        _, _, _, model_p = self.model.symbols
        for name in sorted(set(model_p) & set(a.gains)):
            problems.append(
                f"model {self.model.name!r} has a parameter {name!r}, which "
                f"is also the name of a gain of the protocol (the loop's "
                f"parameter `<agent>_{name}` would be both); rename the "
                f"model parameter")
        for b in self.blocks:
            allowed = set(b.input_symbols()) | set(b.state_symbols())
            exprs = list(b.outputs.items()) + [
                (f"d{k}/dt", d) for k, (_, d) in b.states.items()]
            for sig, expr in exprs:
                for sym in sp.Matrix(expr).free_symbols:
                    info = a.info.get(sym)
                    if info is None:
                        problems.append(f"block {b.name!r}, {sig}: symbol "
                                        f"{sym} is not an agent symbol")
                    elif info.kind in ("gain", "model", "graph"):
                        continue
                    elif sym not in allowed:
                        problems.append(
                            f"block {b.name!r}, {sig}: reads {info.kind} "
                            f"signal {info.signal!r}, which is not among its "
                            f"inputs or states; add it to `inputs`")
            for vec in b.inputs:
                for sym in vec:
                    info = a.info.get(sym)
                    if info is None or info.kind in ("gain", "model",
                                                     "graph", "state"):
                        problems.append(f"block {b.name!r}: input {sym} is "
                                        f"not a signal")
                    elif info.kind in ("own", "plant") and \
                            info.signal not in pub:
                        problems.append(f"block {b.name!r} reads "
                                        f"{info.signal!r}, which no block "
                                        f"publishes")
        from masndo.protocols.saturation import Saturation, SaturationSlope
        for b in self.blocks:
            exprs = list(b.outputs.items()) + [
                (f"d{k}/dt", d) for k, (_, d) in b.states.items()]
            for sig, expr in exprs:
                found = sorted({type(f).__name__ for f in
                                sp.Matrix(expr).atoms(
                                    *_NONSMOOTH, Saturation,
                                    SaturationSlope)})
                if found:
                    problems.append(
                        f"block {b.name!r}, {sig}: uses {found}, which switch; "
                        f"a protocol must be smooth (no path locates events "
                        f"of the controller): write a smooth law (tanh, a "
                        f"smooth saturation) instead (a bound on the plant "
                        f"input is `Agent.u_max`)")
        for name in self.protocol.messages:
            if name not in pub:
                problems.append(f"message {name!r} is published by no block")
        problems = list(dict.fromkeys(problems))       # each once
        if problems:
            raise ProtocolError(problems, header=f"protocol "
                                f"{self.protocol.name!r} for model "
                                f"{self.model.name!r}:")
        self.order = self._order()
        # the messages may not depend on the neighbours (no algebraic loop
        # across the graph)
        bad = [msg for msg in self.protocol.messages
               if "neighbours" in self.depends_on(msg)]
        if bad:
            raise ProtocolError(
                f"protocol {self.protocol.name!r}: message(s) {bad} depend on "
                f"the neighbours' messages (an algebraic loop over the "
                f"graph); a message may read only the agent's own states "
                f"and the leader")

    def _size(self, signal):
        """The number of entries of own signal `signal` as published."""
        if self.publisher.get(signal) == "plant":
            return self.m
        return sp.Matrix(self.expression(signal)).rows

    def _size_problems(self):
        """Sizes that disagree: a block state's symbols, derivative and
        initial value; the output layout's signals; ``u``."""
        out = []
        for b in self.blocks:
            for sig, expr in b.outputs.items():
                if sp.Matrix(expr).cols != 1:
                    out.append(f"block {b.name!r}: output {sig!r} has shape "
                               f"{sp.Matrix(expr).shape}; publish a column "
                               f"(k, 1)")
            for st, (syms, deriv) in b.states.items():
                k = len(list(syms))
                shape = sp.Matrix(deriv).shape
                if shape != (k, 1):
                    out.append(f"block {b.name!r}: state {st!r} has {k} "
                               f"symbols but its derivative has shape "
                               f"{shape}; give a ({k}, 1) derivative")
                if st in b.initial:
                    ishape = sp.Matrix(b.initial[st]).shape
                    if ishape != (k, 1):
                        out.append(f"block {b.name!r}: state {st!r} has {k} "
                                   f"symbols but its initial value has "
                                   f"shape {ishape}; give a ({k}, 1) value")
            for st in b.initial:
                if st not in b.states:
                    out.append(f"block {b.name!r}: `initial` names {st!r}, "
                               f"which is not one of its states "
                               f"{list(b.states)}")
        if "u" not in self.publisher:
            out.append(f"no block publishes the plant input 'u' ({self.s} "
                       f"entries); the last level must publish it")
        elif self._size("u") != self.s:
            out.append(f"block {self.publisher['u']!r} publishes 'u' with "
                       f"{self._size('u')} entries; the model "
                       f"{self.model.name!r} has s = {self.s} inputs")
        try:
            layout = self.protocol.outputs(self.n, self.m, self.s)
        except Exception as err:            # noqa: BLE001 (user code)
            return out + [f"`outputs({self.n}, {self.m}, {self.s})` "
                          f"raised {type(err).__name__}: {err}"]
        for label, sig, size in layout:
            if sig not in self.publisher:
                out.append(f"`outputs()` lists {label!r} reading signal "
                           f"{sig!r}, which no block publishes; publish it "
                           f"or drop it from `outputs()`")
            elif self._size(sig) != size:
                out.append(f"`outputs()` lists {label!r} with {size} "
                           f"entries, but {sig!r} is published by "
                           f"{self.publisher[sig]!r} with "
                           f"{self._size(sig)}; make them agree")
        return out

    def gain_rule(self, name: str) -> str | None:
        """The rule gain `name` was declared with (``"spd"``,
        ``"positive"``, ``"bound"`` or None; `AgentSymbols.gain`)."""
        return self.symbols.gain_rule(name)

    @functools.cached_property
    def gain_users(self) -> dict[str, set[str]]:
        """``{gain name: set of block names}``: the blocks whose outputs,
        derivatives or initial values read each gain."""
        a = self.symbols
        out: dict[str, set[str]] = {name: set() for name in self.gains()}
        for b in self.blocks:
            exprs = (list(b.outputs.values()) +
                     [d for _, d in b.states.values()] +
                     list(b.initial.values()))
            for expr in exprs:
                for sym in sp.Matrix(expr).free_symbols:
                    info = a.info.get(sym)
                    if info is not None and info.kind == "gain":
                        out[info.signal].add(b.name)
        return out

    def expression(self, signal: str) -> sp.Matrix:
        """The expression a block publishes as `signal`."""
        return self.block(self.publisher[signal]).outputs[signal]

    def _reads(self, block, signal):
        """The own signals `block`'s output `signal` reads."""
        a = self.symbols
        out = set()
        for sym in sp.Matrix(block.outputs[signal]).free_symbols:
            info = a.info.get(sym)
            if info is not None and info.kind == "own":
                out.add(info.signal)
        return out

    def _order(self):
        done = {s for s, p in self.publisher.items() if p == "plant"}
        todo = [(b.name, sig) for b in self.blocks for sig in b.outputs]
        order = []
        while todo:
            ready = [(b, s) for b, s in todo
                     if self._reads(self.block(b), s) <= done]
            if not ready:
                raise ProtocolError(
                    [f"{b}.{s} reads "
                     f"{sorted(self._reads(self.block(b), s) - done)}"
                     for b, s in todo],
                    header=f"protocol {self.protocol.name!r}: an algebraic "
                    f"loop among the agent's blocks (each output below "
                    f"waits for another; break the loop with a state, as "
                    f"the DSC filter does, or read an earlier signal):")
            order += ready
            done |= {s for _, s in ready}
            todo = [t for t in todo if t not in ready]
        return order

    def depends_on(self, signal: str,
                   seen: set[str] | None = None) -> set[str]:
        """The kinds of symbols (``plant``, ``state``, ``neighbours``,
        ``leader``, ...) that own signal `signal` depends on, through every
        block it reads."""
        a = self.symbols
        seen = set() if seen is None else seen
        if signal in seen:
            return set()
        seen.add(signal)
        if self.publisher.get(signal) == "plant":
            return {"plant"}
        kinds: set[str] = set()
        for sym in sp.Matrix(self.expression(signal)).free_symbols:
            info = a.info[sym]
            if info.kind == "own":
                kinds |= self.depends_on(info.signal, seen)
            else:
                kinds.add(info.kind)
        return kinds


def parameter_entries(
        definition: AgentDefinition,
) -> list[tuple[str, int | tuple[int, int] | str, sp.Symbol]]:
    """The flat parameter vector of the generated code, entry by entry.

    The order is fixed: gains sorted by name, entries row-major; then
    the model parameters in sorted-name order.

    Parameters
    ----------
    definition : AgentDefinition
        One agent's controller.

    Returns
    -------
    list of tuple
        ``[(gain name, index, symbol)]`` of every gain entry (index a
        ``(row, col)`` pair for a matrix gain, an int for a vector gain),
        then ``[("model", name, symbol)]`` of the model's parameters.

    Examples
    --------
    >>> from masndo.protocols import parameter_entries
    >>> d = masndo.get_protocol("paper").definition(
    ...     masndo.models.get_model("paper"))
    >>> entries = parameter_entries(d)
    >>> len(entries)
    27
    >>> entries[:2]
    [('C1', (0, 0), gain_C1_0_0), ('C1', (0, 1), gain_C1_0_1)]
    >>> entries[-2:]
    [('tau1', 1, gain_tau1_1), ('model', 'c', c)]
    """
    out: list[tuple[str, int | tuple[int, int] | str, sp.Symbol]] = []
    for name in sorted(definition.gains()):
        G = definition.gains()[name]
        for k, sym in enumerate(G):
            idx = (k // G.cols, k % G.cols) if G.cols > 1 else k
            out.append((name, idx, sym))
    _, _, _, p = definition.model.symbols
    for name in sorted(p):
        out.append(("model", name, p[name]))
    return out


# -- the registry ---------------------------------------------------------

#: The registered protocols, ``{name: Protocol}`` (`register`).
PROTOCOLS: dict[str, Protocol] = {}


def register(protocol: Protocol | type[Protocol]) -> Protocol:
    """Register a `Protocol` instance (or class) under its `name`.

    A name already registered is refused, unless it is registered to an
    instance of the same class (registering a class again replaces its
    instance).  ``masndo.register_protocol`` is this function.

    Parameters
    ----------
    protocol : Protocol or type of Protocol
        The protocol, or its class (instantiated with no arguments).

    Returns
    -------
    Protocol
        The registered instance.

    Raises
    ------
    ProtocolError
        `protocol` is not a `Protocol` with a `name`, or its name is
        registered to a protocol of another class.

    Examples
    --------
    >>> from masndo.protocols import PROTOCOLS, Corrected, register
    >>> class Variant(Corrected):
    ...     name = "variant"
    >>> register(Variant)
    <Variant 'variant'>
    >>> masndo.get_protocol("variant")
    <Variant 'variant'>
    >>> class Other(Corrected):
    ...     name = "variant"
    >>> register(Other)
    Traceback (most recent call last):
    ...
    masndo.errors.ProtocolError: a protocol 'variant' is already
    registered (<Variant 'variant'>)
    >>> del PROTOCOLS["variant"]        # leave the registry as it was
    """
    if isinstance(protocol, type):
        protocol = protocol()
    if not isinstance(protocol, Protocol) or not protocol.name:
        raise ProtocolError("register(): give a Protocol with a `name`")
    if protocol.name in PROTOCOLS and \
            type(PROTOCOLS[protocol.name]) is not type(protocol):
        raise ProtocolError(f"a protocol {protocol.name!r} is already "
                            f"registered ({PROTOCOLS[protocol.name]!r})")
    PROTOCOLS[protocol.name] = protocol
    return protocol


def get_protocol(protocol: str | Protocol | type[Protocol]) -> Protocol:
    """A `Protocol` from a registered name or an instance (or class).

    Parameters
    ----------
    protocol : str, Protocol or type of Protocol
        A name in `PROTOCOLS` (``"corrected"``, ``"paper"``,
        ``"leader_observer"``), a protocol (returned as it is) or a
        protocol class (instantiated with no arguments).

    Returns
    -------
    Protocol

    Raises
    ------
    ProtocolError
        `protocol` is neither a protocol nor a registered name.

    Examples
    --------
    >>> from masndo.protocols import Corrected, get_protocol
    >>> get_protocol("paper")
    <Paper 'paper'>
    >>> get_protocol(Corrected)
    <Corrected 'corrected'>
    >>> get_protocol("nope")
    Traceback (most recent call last):
    ...
    masndo.errors.ProtocolError: unknown protocol 'nope'; the protocols
    are ['corrected', ...] (or give a masndo.protocols.Protocol)
    """
    if isinstance(protocol, Protocol):
        return protocol
    if isinstance(protocol, type) and issubclass(protocol, Protocol):
        return protocol()
    if isinstance(protocol, str) and protocol in PROTOCOLS:
        return PROTOCOLS[protocol]
    raise ProtocolError(f"unknown protocol {protocol!r}; the protocols are "
                        f"{sorted(PROTOCOLS)} (or give a "
                        f"masndo.protocols.Protocol)")
