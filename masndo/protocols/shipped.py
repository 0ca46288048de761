"""The two shipped protocols (``docs/theory.md``).

``corrected`` (the default): distributed DSC with neighbour feed-forward;
each agent reads its neighbours' ``x1`` and estimated output velocity
``v``.  ``paper``: the first-level law as printed (Eq. 11), which drives
every output to 0 instead of y_r; kept to show that defect.
"""

from masndo.protocols.base import AgentSymbols, Block, register
from masndo.protocols.dsc import DSCProtocol

__all__ = ["Corrected", "Paper"]


class Corrected(DSCProtocol):
    """Distributed DSC with neighbour feed-forward (docs/theory.md).

    The default protocol, registered as ``corrected``.  Each agent
    publishes its estimated output velocity ``v`` (block ``message``) and
    reads its neighbours' ``x1`` and ``v``; the level-1 law
    (`first_level`) feeds ``sum_j a_ij v_j`` and ``h dy_r`` forward.

    Raises
    ------
    masndo.errors.ProtocolError
        `definition`: for a model with a parameter named as one of the
        protocol's gains (``C1``, ``tau1``, ``L1``, ...) or whose F^q or
        G^q switch (``Abs``, ``sign``, ...), or, with ``saturate=True``,
        a parameter ``umax``; `first_level`: an `AgentSymbols` whose
        messages lack ``v``, `consensus` (and so `blocks`,
        `DSCProtocol`): one whose messages lack ``x1``.
    masndo.errors.ModelError
        `definition`: if the model's equations do not give a valid
        strict-feedback definition.

    Examples
    --------
    >>> from masndo.models import get_model
    >>> from masndo.protocols import Corrected
    >>> p = Corrected()
    >>> p.name, p.messages
    ('corrected', ('x1', 'v'))
    >>> d = p.definition(get_model("paper"))
    >>> [b.name for b in d.blocks]
    ['consensus', 'monitor', 'ndo1', 'ndo2', 'message', 'law1', 'filter1',
     'law2']
    >>> d.block("message").outputs["v"].T
    Matrix([[Dhat1_0 + x1_0*sin(x1_0) + x2_0, Dhat1_1 + x1_1 + x2_1]])
    """

    name = "corrected"
    messages = ("x1", "v")
    description = ("distributed DSC with neighbour feed-forward "
                   "(the default; docs/theory.md)")

    def message(self, a: AgentSymbols) -> Block:
        """``v = F^1 + G^1 x^2 + Dhat^1``, the agent's estimated output
        velocity."""
        Dhat = a.signal("Dhat1")
        return Block("message", [a.x(1), a.x(2), Dhat],
                     {"v": a.F(1) + a.G(1) * a.x(2) + Dhat})

    def first_level(self, a: AgentSymbols) -> Block:
        """The corrected first-level law, with ``b = d_i + h_i``.

        ::

            alpha^1 = (G^1)^{-1} [-F^1 - Dhat^1
                                  + (sum_j a_ij v_j + h dy_r - C^1 z^1) / b]
            c^1     = b (G^1)^T z^1
        """
        Dhat, z1 = a.signal("Dhat1"), a.signal("z1")
        nbr, dyr = a.neighbours("v"), a.leader("dyr")
        C = a.gain("C1", (a.m, a.m), rule="spd")
        alpha = a.solve_G(1, -a.F(1) - Dhat + (nbr + a.h * dyr - C * z1)
                          / a.b)
        return Block("law1", [a.x(1), Dhat, z1, nbr, dyr],
                     {"alpha1": alpha, "c1": a.b * a.G(1).T * z1},
                     equations="docs/theory.md (corrects Eq. (11))")


class Paper(DSCProtocol):
    """The first-level law as printed, Eq. (11) (does not track).

    Registered as ``paper``.  Neighbours read ``x1`` only; the law
    drives every output to 0 instead of y_r, and is kept to show that
    defect (module docstring).

    Raises
    ------
    masndo.errors.ProtocolError
        `definition`: for a model with a parameter named as one of the
        protocol's gains (``C1``, ``tau1``, ``L1``, ...) or whose F^q or
        G^q switch (``Abs``, ``sign``, ...), or, with ``saturate=True``,
        a parameter ``umax``; `consensus` (and so `blocks`,
        `DSCProtocol`): an `AgentSymbols` whose messages lack ``x1``.
    masndo.errors.ModelError
        `definition`: if the model's equations do not give a valid
        strict-feedback definition.

    Examples
    --------
    >>> from masndo.models import get_model
    >>> from masndo.protocols import Paper
    >>> p = Paper()
    >>> p.name, p.messages
    ('paper', ('x1',))
    >>> law1 = p.definition(get_model("paper")).block("law1")
    >>> law1.equations, list(law1.outputs)
    ('Eq. (11)', ['alpha1', 'c1'])
    """

    name = "paper"
    messages = ("x1",)
    description = "the paper's law as printed (Eq. 11; does not track)"

    def first_level(self, a: AgentSymbols) -> Block:
        """The first-level law as printed, with ``varpi = h y_r``.

        ::

            alpha^1 = -(G^1)^{-1} [C^1 (z^1 + varpi) + F^1 + Dhat^1]
            c^1     = (G^1)^T (z^1 + varpi)                   (Eq. 16)
        """
        Dhat, z1, yr = a.signal("Dhat1"), a.signal("z1"), a.leader("yr")
        C = a.gain("C1", (a.m, a.m), rule="spd")
        w = z1 + a.h * yr
        alpha = -a.solve_G(1, C * w + a.F(1) + Dhat)
        return Block("law1", [a.x(1), Dhat, z1, yr],
                     {"alpha1": alpha, "c1": a.G(1).T * w},
                     equations="Eq. (11)")


register(Corrected)
register(Paper)
