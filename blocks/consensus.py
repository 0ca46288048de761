"""The consensus error of an agent, Eq. (2), and its tracking-error monitor,
generated on their own from the protocols' definition
(`masndo.protocols.DSCProtocol.consensus`, `monitor`).

``z1_i = sum_j a_ij (x1_i - x1_j) + h_i (x1_i - y_r)``: a static linear
block (`control.StateSpace` with no states) reading the agent's own ``x1``,
each neighbour's ``<j>__x1`` and, if pinned, the leader's ``yr``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import control as ct

__all__ = ["consensus_block", "tracking_monitor", "static_block"]


def static_block(D: np.ndarray, inputs: Sequence[str],
                 outputs: Sequence[str], name: str) -> ct.StateSpace:
    """A static linear block ``y = D u`` (a `control.StateSpace` with no
    states)."""
    k = D.shape[1]
    return ct.ss(np.zeros((0, 0)), np.zeros((0, k)), np.zeros((D.shape[0], 0)),
                 D, inputs=inputs, outputs=outputs, name=name)


def consensus_block(m: int, neighbours: Mapping[str, float], h: float,
                    name: str = "consensus") -> ct.StateSpace:
    """The consensus error of Eq. (2): ``neighbours`` maps a neighbour's
    agent name to the weight a_ij > 0; ``h`` is the pinning weight (the
    ``yr`` input exists only if h > 0).

    ``z1 = sum_j a_ij (x1 - <j>__x1) + h (x1 - yr)``: inputs ``x1[l]``,
    each neighbour's ``<j>__x1[l]`` (in the order of `neighbours`) and,
    if pinned, ``yr[l]``; output ``z1[l]``; no states.  The weights are
    not checked here.

    Parameters
    ----------
    m : int
        The number of outputs (components).
    neighbours : mapping of str to float
        ``{neighbour's agent name: a_ij}``.
    h : float
        The pinning weight (0 for an agent the leader does not pin).
    name : str, optional
        The system's name.

    Returns
    -------
    control.StateSpace
        A static block (``D`` only).

    Raises
    ------
    masndo.errors.DimensionError
        If `m` is not a positive int.

    Examples
    --------
    >>> from masndo.blocks import consensus_block
    >>> z1 = consensus_block(1, {"A2": 1.0, "A3": 0.5}, 1.0)
    >>> z1.input_labels
    ['x1[0]', 'A2__x1[0]', 'A3__x1[0]', 'yr[0]']
    >>> z1.D
    array([[ 2.5, -1. , -0.5, -1. ]])
    >>> consensus_block(1, {"A2": 1.0}, 0.0).input_labels    # not pinned
    ['x1[0]', 'A2__x1[0]']
    """
    from masndo.blocks.filter import _model_for
    from masndo.blocks.generated import standalone_block
    return standalone_block("corrected", _model_for(m, 1), "consensus", {},
                            neighbours=neighbours, h=h, name=name)


def tracking_monitor(m: int, name: str = "monitor") -> ct.StateSpace:
    """``e = y - y_r`` (a measurement tap, not used by any law).

    Inputs ``x1[l]`` and ``yr[l]``; output ``e[l]``; no states.

    Parameters
    ----------
    m : int
        The number of outputs (components).
    name : str, optional
        The system's name.

    Returns
    -------
    control.StateSpace
        A static block (``D`` only).

    Raises
    ------
    masndo.errors.DimensionError
        If `m` is not a positive int.

    Examples
    --------
    >>> from masndo.blocks import tracking_monitor
    >>> e = tracking_monitor(2)
    >>> e.input_labels, e.output_labels
    (['x1[0]', 'x1[1]', 'yr[0]', 'yr[1]'], ['e[0]', 'e[1]'])
    >>> e.D
    array([[ 1.,  0., -1.,  0.],
           [ 0.,  1.,  0., -1.]])
    """
    from masndo.blocks.filter import _model_for
    from masndo.blocks.generated import standalone_block
    return standalone_block("corrected", _model_for(m, 1), "monitor", {},
                            name=name)
