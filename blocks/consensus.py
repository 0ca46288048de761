"""The consensus error of an agent, Eq. (2), and its tracking-error monitor,
generated on their own from the protocols' definition
(`masndo.protocols.DSCProtocol.consensus`, `monitor`).

``z1_i = sum_j a_ij (x1_i - x1_j) + h_i (x1_i - y_r)``: a static linear
block (`control.StateSpace` with no states) reading the agent's own ``x1``,
each neighbour's ``<j>__x1`` and, if pinned, the leader's ``yr``.
"""

import numpy as np
import control as ct

__all__ = ["consensus_block", "tracking_monitor", "static_block"]


def static_block(D, inputs, outputs, name):
    """A static linear block ``y = D u`` (a `control.StateSpace` with no
    states)."""
    k = D.shape[1]
    return ct.ss(np.zeros((0, 0)), np.zeros((0, k)), np.zeros((D.shape[0], 0)),
                 D, inputs=inputs, outputs=outputs, name=name)


def consensus_block(m, neighbours, h, name="consensus"):
    """``neighbours`` maps a neighbour's agent name to the weight a_ij > 0;
    ``h`` is the pinning weight (the ``yr`` input exists only if h > 0)."""
    from masndo.blocks.filter import _model_for
    from masndo.blocks.generated import standalone_block
    return standalone_block("corrected", _model_for(m, 1), "consensus", {},
                            neighbours=neighbours, h=h, name=name)


def tracking_monitor(m, name="monitor"):
    """``e = y - y_r`` (a measurement tap, not used by any law)."""
    from masndo.blocks.filter import _model_for
    from masndo.blocks.generated import standalone_block
    return standalone_block("corrected", _model_for(m, 1), "monitor", {},
                            name=name)
