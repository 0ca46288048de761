"""The blocks both shipped protocols share: NDOs, DSC filters, the
backstepping levels q >= 2, the consensus error and the tracking monitor
(``docs/theory.md``, "Blocks common to both protocols").

`DSCProtocol` assembles an agent's controller from one method per block;
a protocol that differs in one law overrides that method only (the two
shipped protocols override `first_level` and `message`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
import sympy as sp

from masndo.protocols.base import AgentSymbols, Block, Protocol

if TYPE_CHECKING:                                   # pragma: no cover
    import numpy.typing as npt

    from masndo.loop.network import Agent

__all__ = ["DSCProtocol"]


class DSCProtocol(Protocol):
    """NDO + DSC backstepping over a graph with a virtual leader.

    Subclasses implement `first_level` (the level-1 law, publishing
    ``alpha1`` and the cross term ``c1``) and may add a `message` block.
    `blocks` assembles, in this order: `consensus`, `monitor`, one
    `observer` per level, the `message` (if any), `first_level`, one
    `dsc_filter` per level q < n and one `level` law per level q >= 2.
    A subclass sets `name` and `messages` as for any `Protocol`;
    `messages` must include ``x1``, which the `consensus` block reads
    from the neighbours.

    Raises
    ------
    masndo.errors.ProtocolError
        `consensus` (and so `blocks` and `definition`): if `messages`
        does not include ``x1``; `definition`: as `Protocol.definition`
        (a controller that is not valid for the model, every problem
        listed).
    masndo.errors.ModelError
        `definition`: if the model's equations do not give a valid
        strict-feedback definition.
    NotImplementedError
        `first_level` (and so `blocks` and `definition`) of a subclass
        that does not implement it.

    Examples
    --------
    A variant of the shipped ``paper`` protocol that differs in the
    level-1 law only (the law of `Paper` without the leader term):

    >>> from masndo.models import get_model
    >>> from masndo.protocols import Block, DSCProtocol
    >>> class Plain(DSCProtocol):
    ...     name = "plain"
    ...     messages = ("x1",)
    ...
    ...     def first_level(self, a):
    ...         Dhat, z1 = a.signal("Dhat1"), a.signal("z1")
    ...         C = a.gain("C1", (a.m, a.m), rule="spd")
    ...         alpha = -a.solve_G(1, C * z1 + a.F(1) + Dhat)
    ...         return Block("law1", [a.x(1), Dhat, z1],
    ...                      {"alpha1": alpha, "c1": a.G(1).T * z1})
    >>> d = Plain().definition(get_model("paper"))
    >>> [b.name for b in d.blocks]
    ['consensus', 'monitor', 'ndo1', 'ndo2', 'law1', 'filter1', 'law2']
    >>> d.block("filter1").outputs["dabar1"].T
    Matrix([[(alpha1_0 - state_abar1_0)/gain_tau1_0,
             (alpha1_1 - state_abar1_1)/gain_tau1_1]])
    >>> sorted(d.gains())
    ['C1', 'C2', 'Dhat01', 'Dhat02', 'L1', 'L2', 'p1', 'p2', 'tau1']
    """

    def blocks(self, a: AgentSymbols, use_ndo: bool = True) -> list[Block]:
        out = [self.consensus(a), self.monitor(a)]
        out += [self.observer(a, q, use_ndo) for q in range(1, a.n + 1)]
        msg = self.message(a)
        if msg is not None:
            out.append(msg)
        out.append(self.first_level(a))
        out += [self.dsc_filter(a, q) for q in range(1, a.n)]
        out += [self.level(a, q) for q in range(2, a.n + 1)]
        return out

    # -- the blocks -------------------------------------------------------

    def consensus(self, a: AgentSymbols) -> Block:
        """``z1 = sum_j a_ij (x1_i - x1_j) + h_i (x1_i - y_r)``, Eq. (2)."""
        x1, yr = a.x(1), a.leader("yr")
        nbr = a.neighbours("x1")
        return Block("consensus", [x1, nbr, yr],
                     {"z1": a.b * x1 - nbr - a.h * yr}, equations="Eq. (2)")

    def monitor(self, a: AgentSymbols) -> Block:
        """``e = y - y_r``, the tracking error (a measurement tap)."""
        x1, yr = a.x(1), a.leader("yr")
        return Block("monitor", [x1, yr], {"e": x1 - yr})

    def ndo_design(self, a: AgentSymbols,
                   q: int) -> tuple[sp.Matrix, sp.Matrix]:
        """``(P^q, L^q)``: the observer's design function and its Jacobian
        ``dP/dx^q``; linear, ``P = L x^q + p``, with gains ``L{q}``,
        ``p{q}``."""
        L = a.gain(f"L{q}", (a.m, a.m))
        p = a.gain(f"p{q}", (a.m,))
        return L * a.x(q) + p, L

    def observer(self, a: AgentSymbols, q: int,
                 use_ndo: bool = True) -> Block:
        """The level-q NDO, Eqs. (9)-(10) (and (14)-(15), (19)-(20),
        (24)-(25))::

            Dhat^q = eta^q + P^q
            deta^q/dt = -L^q eta^q - L^q (P^q + F^q + G^q x^{q+1})

        with ``x^{n+1} = u``; ``eta(0) = Dhat0 - P(xbar(0))`` (``Dhat0``
        zero unless the agent gives one)."""
        name = f"ndo{q}"
        if not use_ndo:                       # estimates nothing
            return Block(name, [], {f"Dhat{q}": sp.zeros(a.m, 1)},
                         equations="(no observer)")
        nxt = a.x(q + 1) if q < a.n else a.u
        eta = a.state(f"eta{q}")
        P, L = self.ndo_design(a, q)
        deta = -L * eta - L * (P + a.F(q) + a.G(q) * nxt)
        D0 = a.gain(f"Dhat0{q}", (a.m,))
        return Block(name, [a.xbar(q), nxt], {f"Dhat{q}": eta + P},
                     states={f"eta{q}": (eta, deta)},
                     initial={f"eta{q}": D0 - P},
                     equations="Eqs. (9)-(10), (14)-(15), (19)-(20), "
                               "(24)-(25)")

    def dsc_filter(self, a: AgentSymbols, q: int) -> Block:
        """The level-q first-order filter, Eq. (5)::

            tau dabar^q/dt + abar^q = alpha^q,   abar^q(0) = alpha^q(0)

        publishing ``abar{q}`` and ``dabar{q} = (alpha - abar) / tau``."""
        alpha = a.signal(f"alpha{q}")
        abar = a.state(f"abar{q}")
        tau = a.gain(f"tau{q}", (a.m,), rule="positive")
        dabar = sp.Matrix([(alpha[l] - abar[l]) / tau[l]
                           for l in range(a.m)])
        return Block(f"filter{q}", [alpha],
                     {f"abar{q}": abar, f"dabar{q}": dabar},
                     states={f"abar{q}": (abar, dabar)},
                     initial={f"abar{q}": alpha}, equations="Eq. (5)")

    def level(self, a: AgentSymbols, q: int) -> Block:
        """The level-q law, q >= 2, common to both protocols.

        Eqs. (16), (21), (26) (the last with ``(G^n)^T`` for ``G^n``)::

            z^q     = x^q - abar^{q-1}                          Eqs. (3), (4)
            alpha^q = (G^q)^{-1} [-C^q z^q - c^{q-1} - F^q - Dhat^q
                                  + dabar^{q-1}/dt]             (u at q = n)
            c^q     = (G^q)^T z^q     (the next level's cross term)
        """
        final = q == a.n
        abar, dabar = a.signal(f"abar{q - 1}"), a.signal(f"dabar{q - 1}")
        Dhat, cprev = a.signal(f"Dhat{q}"), a.signal(f"c{q - 1}")
        C = a.gain(f"C{q}", (a.m, a.m), rule="spd")
        z = a.x(q) - abar
        v = a.solve_G(q, -C * z - cprev - a.F(q) - Dhat + dabar)
        outputs = {("u" if final else f"alpha{q}"): v, f"z{q}": z}
        if not final:
            outputs[f"c{q}"] = a.G(q).T * z
        return Block(f"law{q}", [a.xbar(q), abar, dabar, Dhat, cprev],
                     outputs, equations="Eqs. (16), (21), (26)")

    def message(self, a: AgentSymbols) -> Block | None:
        """The block publishing what neighbours read besides ``x1``, or
        None."""
        return None

    def first_level(self, a: AgentSymbols) -> Block:
        """The level-1 law: publishes ``alpha1`` and ``c1``."""
        raise NotImplementedError

    # -- the gains' values ----------------------------------------------

    def gain_values(self,
                    agent: Agent) -> dict[str, npt.NDArray[np.float64]]:
        """`Protocol.gain_values` plus ``Dhat0{q}`` (the initial estimates,
        zero by default)."""
        out = super().gain_values(agent)
        resolved: Any = agent       # `Agent.resolved`: a model instance
        n, m = resolved.model.n, resolved.model.m
        for q in range(1, n + 1):
            out[f"Dhat0{q}"] = (np.zeros(m) if resolved.Dhat0 is None else
                                np.asarray(resolved.Dhat0[q - 1],
                                           dtype=float))
        return out
