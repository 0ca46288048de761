"""The ``leader_observer`` protocol: a distributed observer of the
leader's exosystem, then DSC tracking of the agent's own estimate
(docs/guide/defining-protocols.md, "The leader observer").

The leader's y_r is a sum of sinusoids, the output of a linear exosystem
``v' = S v, y_r = Q v`` (`masndo.blocks.sources.exosystem`).  Only pinned
agents read the leader, and only its state ``v0``; every agent i runs::

    vhat_i' = S vhat_i + mu (sum_j a_ij (vhat_j - vhat_i)
                             + h_i (v0 - vhat_i)),      vhat_i(0) = 0
    yhat_i  = Q vhat_i,   dyhat_i = Q S vhat_i

and the corrected DSC structure on its local tracking error ``z1 = x1 -
yhat_i`` (no neighbour x1 coupling).  Neighbours exchange ``vhat``; nobody
reads dy_r or ddy_r.

S and Q reach the definition as numbers: the protocol is bound to its
leader (`LeaderObserver.for_leader`, which every `masndo.Network` calls),
and a bound copy compares and hashes by (S, Q), so the definitions' cache
(`Protocol.definition`) and the generated code key on the exosystem.  The
registered ``leader_observer`` is unbound: its definition is refused
until bound.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import TYPE_CHECKING, Self

import numpy as np
import sympy as sp

from masndo.errors import ProtocolError
from masndo.protocols.base import AgentSymbols, Block, register
from masndo.protocols.dsc import DSCProtocol

if TYPE_CHECKING:                                   # pragma: no cover
    import numpy.typing as npt

    from masndo.blocks.sources import SumOfSinusoids
    from masndo.loop.network import Agent

__all__ = ["LeaderObserver", "MU_DEFAULT"]

#: The observer gain ``mu`` when the agent gives none (`Agent.gains`).
MU_DEFAULT = 10.0


class LeaderObserver(DSCProtocol):
    """Distributed observer of the leader's exosystem + local DSC tracking.

    Registered (unbound) as ``leader_observer``.  Every agent runs an
    observer ``vhat`` of the leader's exosystem state (block ``exo``, the
    `message` neighbours read) and tracks its own estimate ``yhat = Q
    vhat`` (module docstring).  A bound protocol compares and hashes
    equal to every protocol bound to the same (S, Q).

    Parameters
    ----------
    S, Q : array_like, optional
        The exosystem (``(k, k)`` and ``(m, k)``); None for the unbound,
        registered protocol (`for_leader` binds it).

    Attributes
    ----------
    S, Q : numpy.ndarray or None
        The exosystem's matrices (read-only copies), None if unbound.

    Raises
    ------
    ProtocolError
        Only one of `S` and `Q` is given, or they are not finite
        ``(k, k)`` and ``(m, k)`` matrices with k >= 1.

    Examples
    --------
    Bound to the exosystem of ``y_r = (sin t, cos t)``:

    >>> from masndo.models import get_model
    >>> from masndo.protocols import LeaderObserver
    >>> p = LeaderObserver(S=[[0, 1], [-1, 0]], Q=[[1, 0], [0, 1]])
    >>> p, p.order, p.messages
    (<LeaderObserver 'leader_observer' (k=2)>, 2, ('vhat',))
    >>> d = p.definition(get_model("paper"))
    >>> [b.name for b in d.blocks]
    ['consensus', 'monitor', 'ndo1', 'ndo2', 'exo', 'law1', 'filter1',
     'law2']
    >>> d.block("exo").outputs["yhat"].T
    Matrix([[1.0*state_vhat_0, 1.0*state_vhat_1]])
    >>> p == LeaderObserver(p.S, p.Q)
    True

    The registered protocol is unbound until `for_leader`:

    >>> masndo.get_protocol("leader_observer")
    <LeaderObserver 'leader_observer' (unbound)>
    >>> LeaderObserver(S=[[0.0]])
    Traceback (most recent call last):
    ...
    masndo.errors.ProtocolError: LeaderObserver(S, Q): give both or neither
    """

    name = "leader_observer"
    messages = ("vhat",)
    description = ("distributed observer of the leader's exosystem, local "
                   "DSC tracking of the estimate (only pinned agents read "
                   "the leader; docs/guide/defining-protocols.md)")

    S: npt.NDArray[np.float64] | None
    Q: npt.NDArray[np.float64] | None

    def __init__(self, S: npt.ArrayLike | None = None,
                 Q: npt.ArrayLike | None = None) -> None:
        if (S is None) != (Q is None):
            raise ProtocolError("LeaderObserver(S, Q): give both or neither")
        if S is None:
            self.S = self.Q = None
            self._key = None
            return
        S, Q = np.array(S, dtype=float), np.array(Q, dtype=float)
        k = S.shape[0] if S.ndim == 2 else -1
        if S.shape != (k, k) or Q.ndim != 2 or Q.shape[1] != k or k < 1 \
                or not (np.all(np.isfinite(S)) and np.all(np.isfinite(Q))):
            raise ProtocolError(
                f"LeaderObserver(S, Q): S must be a finite (k, k) matrix "
                f"and Q a finite (m, k) matrix, k >= 1; got shapes "
                f"{S.shape} and {Q.shape}")
        S.setflags(write=False)
        Q.setflags(write=False)
        self.S, self.Q = S, Q
        self._key = (S.shape, S.tobytes(), Q.shape, Q.tobytes())

    # -- binding to the leader ----------------------------------------------

    def for_leader(self, leader: Iterable[SumOfSinusoids]) -> Self:
        """The protocol bound to `leader`'s exosystem
        (`masndo.blocks.sources.exosystem`)."""
        from masndo.blocks.sources import exosystem
        S, Q, _ = exosystem(list(leader))
        if not S.shape[0]:
            raise ProtocolError(
                "protocol 'leader_observer': the leader's y_r is zero (no "
                "term and no offset), so its exosystem has no state; give "
                "the leader a signal to follow")
        return type(self)(S, Q)

    @property
    def order(self) -> int | None:
        """The exosystem's order k (None if unbound)."""
        return None if self.S is None else self.S.shape[0]

    def __eq__(self, other):
        return type(other) is type(self) and other._key == self._key

    def __hash__(self):
        return hash((type(self), self._key))

    def __repr__(self):
        k = "unbound" if self.S is None else f"k={self.order}"
        return f"<{type(self).__name__} {self.name!r} ({k})>"

    # -- the blocks ------------------------------------------------------

    def blocks(self, a: AgentSymbols, use_ndo: bool = True) -> list[Block]:
        if self.S is None or self.Q is None:            # both or neither
            raise ProtocolError(
                "protocol 'leader_observer' is not bound to a leader: its "
                "blocks hold the leader's exosystem (S, Q); build it through "
                "a masndo.Network (which binds it) or "
                "LeaderObserver().for_leader(leader)")
        if self.Q.shape[0] != a.m:
            raise ProtocolError(
                f"protocol 'leader_observer': the exosystem has "
                f"{self.Q.shape[0]} outputs, the model {a.model.name!r} "
                f"m = {a.m}")
        return super().blocks(a, use_ndo)

    def _matrices(self):
        return sp.Matrix(self.S), sp.Matrix(self.Q)

    def message(self, a: AgentSymbols) -> Block:
        """The observer of the leader's exosystem (block ``exo``)::

            vhat' = S vhat + mu (sum_j a_ij vhat_j - b vhat + h v0)
            yhat = Q vhat,  dyhat = Q S vhat,   vhat(0) = 0

        publishing the message ``vhat`` (its state)."""
        S, Q = self._matrices()
        k = S.rows
        vhat = a.state("vhat", k)
        nbr = a.neighbours("vhat", k)
        v0 = a.leader("v0", k)
        mu = a.gain("mu", (1,), rule="positive")[0]
        dv = S * vhat + mu * (nbr - a.b * vhat + a.h * v0)
        return Block("exo", [nbr, v0],
                     {"vhat": vhat, "yhat": Q * vhat, "dyhat": Q * S * vhat},
                     states={"vhat": (vhat, dv)},
                     equations="leader observer "
                     "(docs/guide/defining-protocols.md)")

    def consensus(self, a: AgentSymbols) -> Block:
        """``z1 = x1 - yhat``: the local tracking error of the estimate."""
        x1, yhat = a.x(1), a.signal("yhat")
        return Block("consensus", [x1, yhat], {"z1": x1 - yhat},
                     equations="leader observer "
                     "(docs/guide/defining-protocols.md)")

    def first_level(self, a: AgentSymbols) -> Block:
        """The first-level law, tracking the leader's estimate.

        ::

            alpha^1 = (G^1)^{-1} [-F^1 - Dhat^1 + dyhat - C^1 z^1]
            c^1     = (G^1)^T z^1
        """
        Dhat, z1, dyhat = a.signal("Dhat1"), a.signal("z1"), \
            a.signal("dyhat")
        C = a.gain("C1", (a.m, a.m), rule="spd")
        alpha = a.solve_G(1, -a.F(1) - Dhat + dyhat - C * z1)
        return Block("law1", [a.x(1), Dhat, z1, dyhat],
                     {"alpha1": alpha, "c1": a.G(1).T * z1},
                     equations="leader observer "
                     "(docs/guide/defining-protocols.md)")

    def outputs(self, n: int, m: int,
                s: int) -> list[tuple[str, str, int]]:
        """`Protocol.outputs` and ``yhat``, the agent's estimate of
        y_r."""
        return super().outputs(n, m, s) + [("yhat", "yhat", m)]

    def gain_values(self,
                    agent: Agent) -> dict[str, npt.NDArray[np.float64]]:
        """`DSCProtocol.gain_values` and ``mu`` (`MU_DEFAULT`; an agent's
        own in `Agent.gains`)."""
        out = super().gain_values(agent)
        out["mu"] = np.array([MU_DEFAULT])
        return out


register(LeaderObserver)
