"""One-pass evaluation of an interconnected python-control system.

`control.InterconnectedSystem` finds its internal signals by Jacobi
sweeps: every block's output is computed from the inputs of the previous
sweep, until no input changes, so a signal that passes through k
feedthrough blocks costs k + 1 sweeps of all blocks, and python-control
repeats them for the output and again for the update.  The paper's loop
needs 7 sweeps of its 41 blocks.

`OnePass` evaluates the same system with each block visited once, in an
order in which every block comes after the blocks it reads through direct
feedthrough (`masndo.blocks.feedthrough.evaluation_order`), with each
block's inputs formed from the interconnect's own ``connect_map`` and
``input_map`` as soon as their sources are known.  The signals, outputs
and next state are the ones python-control computes (the same functions
on the same inputs; `tests/test_onepass.py` checks them against
``system.output`` and ``system.dynamics``), from one visit per block
instead of 14.  `masndo.loop.simulate` uses it for sampled loops and, through
python-control's own `input_output_response`, for continuous ones.
"""

import numpy as np

from masndo.blocks.feedthrough import evaluation_order
from masndo.errors import MasndoError
from masndo import control_adapter as _ct

__all__ = ["OnePass", "one_pass_or_none", "AlgebraicLoopError"]


class AlgebraicLoopError(MasndoError, ValueError):
    """A system whose feedthrough graph has a cycle: it cannot be
    evaluated in one pass (`OnePass`)."""


class OnePass:
    """Evaluate `system` (a `control.InterconnectedSystem`) in one pass.

    Parameters
    ----------
    system : control.InterconnectedSystem

    Raises
    ------
    AlgebraicLoopError
        If the feedthrough graph has a cycle (an algebraic loop): use the
        system's own ``output`` and ``dynamics``.
    """

    def __init__(self, system):
        syslist = list(system.syslist)
        names = [s.name for s in syslist]
        connections = []
        cmap = np.asarray(system.connect_map)
        for k, sys in enumerate(syslist):
            i0 = system.input_offset[k]
            for j, lab in enumerate(sys.input_labels):
                for col in np.flatnonzero(cmap[i0 + j]):
                    src = int(np.searchsorted(system.output_offset, col,
                                              side="right")) - 1
                    connections.append([(sys.name, lab), (names[src], None)])
        order = evaluation_order(syslist, connections)
        if order is None:
            raise AlgebraicLoopError(
                f"{system.name!r} has an algebraic loop (a cycle of blocks "
                f"whose outputs read their inputs at the same instant), so "
                f"it cannot be evaluated in one pass; evaluate it with its "
                f"own output and dynamics")
        self.system = system
        self.noutputs = cmap.shape[1]
        self._steps = []
        for sys in order:
            k = names.index(sys.name)
            ins = slice(system.input_offset[k],
                        system.input_offset[k] + sys.ninputs)
            outs = slice(system.output_offset[k],
                         system.output_offset[k] + sys.noutputs)
            states = slice(system.state_offset[k],
                           system.state_offset[k] + sys.nstates)
            self._steps.append((sys, ins, outs, states,
                                cmap[ins], np.asarray(system.input_map)[ins]))
        self.output_map = np.asarray(system.output_map)
        self._connect = cmap
        self._input_map = np.asarray(system.input_map)

    def signals(self, t, x, u):
        """``(ulist, ylist)`` as python-control's own sweeps
        (`masndo.control_adapter.static_io`):
        every block's inputs, and its outputs followed by its inputs."""
        ninp = self.system.connect_map.shape[0]
        ulist = np.zeros(ninp)
        ylist = np.zeros(self.noutputs + ninp)
        y = ylist[:self.noutputs]
        for sys, ins, outs, states, C, B in self._steps:
            uk = C @ y + B @ u
            ulist[ins] = uk
            ylist[outs] = np.asarray(
                _ct.output(sys, t, x[states], uk)).reshape(-1)
        # A block without feedthrough may precede its sources: its outputs
        # did not need them, but its update does.
        ulist = self._connect @ y + self._input_map @ u
        ylist[self.noutputs:] = ulist
        return ulist, ylist

    def output(self, t, x, u):
        """The system's output at ``(t, x, u)``."""
        return self.output_map @ self.signals(t, x, u)[1]

    def update(self, t, x, u):
        """The next state (discrete) or state derivative (continuous)."""
        return self._update(t, x, self.signals(t, x, u)[0])

    def _update(self, t, x, ulist):
        xnext = np.zeros(self.system.nstates)
        for sys, ins, outs, states, _, _ in self._steps:
            if sys.nstates:
                xnext[states] = np.asarray(
                    _ct.update(sys, t, x[states], ulist[ins])).reshape(-1)
        return xnext

    def output_and_update(self, t, x, u):
        """The system's output at ``(t, x, u)`` and its next state (a
        discrete system) or state derivative (a continuous one)."""
        ulist, ylist = self.signals(t, x, u)
        return self.output_map @ ylist, self._update(t, x, ulist)



def one_pass_or_none(system):
    """`OnePass` of `system`, or None if it cannot be evaluated in one pass
    (not an interconnect, or an algebraic loop): use its own sweeps."""
    if not hasattr(system, "syslist"):
        return None
    try:
        return OnePass(system)
    except AlgebraicLoopError:
        return None
