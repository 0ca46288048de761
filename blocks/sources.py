"""Signal sources: the virtual leader and the external disturbances.

Signals are sums of sinusoids written as data (never code to evaluate)::

    s(t) = offset + sum_k amplitude_k sin(frequency_k t + phase_k)

with frequency in rad/s.  Their time derivatives are exact.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import cast

import numpy as np
import control as ct

from masndo.blocks.signals import LEADER_SIGNALS, vec
from masndo.errors import DimensionError

__all__ = ["Sinusoid", "SumOfSinusoids", "leader_block", "disturbance_block",
           "exosystem", "exosystem_states", "exosystem_layout",
           "EXOSYSTEM_SIGNAL"]

#: The leader's published exosystem state (`leader_block` with
#: ``exosystem=True``), read by agents as ``leader__v0[k]``.
EXOSYSTEM_SIGNAL = "v0"


@dataclass(frozen=True)
class Sinusoid:
    """``amplitude * sin(frequency * t + phase)``.

    One term of a `SumOfSinusoids` (which checks that the values are
    finite numbers; a `Sinusoid` on its own checks nothing).

    Parameters
    ----------
    amplitude : float
        The amplitude.
    frequency : float
        The angular frequency (rad/s).
    phase : float, optional
        The phase (rad).

    Examples
    --------
    >>> from masndo.blocks import Sinusoid
    >>> Sinusoid(1.0, 2.0)
    Sinusoid(amplitude=1.0, frequency=2.0, phase=0.0)
    >>> c = Sinusoid.cos(2.0, 0.5)          # phase pi/2
    >>> print(f"{c.phase:.4f}")
    1.5708
    """

    amplitude: float
    frequency: float
    phase: float = 0.0

    @classmethod
    def cos(cls, amplitude: float, frequency: float) -> Sinusoid:
        """``amplitude * cos(frequency * t)``."""
        return cls(amplitude, frequency, np.pi / 2)


@dataclass(frozen=True)
class SumOfSinusoids:
    """``offset + sum of terms``; the zero signal by default.

    Calling it (or `derivative`) at time ``t`` gives the signal or its
    exact k-th time derivative.

    Parameters
    ----------
    terms : sequence of Sinusoid, optional
        The terms (kept as a tuple).
    offset : float, optional
        The constant term.

    Raises
    ------
    masndo.errors.DimensionError
        If an amplitude, frequency, phase or the offset is not a finite
        number.

    Examples
    --------
    ``0.1 + sin(2 t) + 0.5 cos(t)``:

    >>> from masndo.blocks import Sinusoid, SumOfSinusoids
    >>> y = SumOfSinusoids([Sinusoid(1.0, 2.0), Sinusoid.cos(0.5, 1.0)],
    ...                    offset=0.1)
    >>> len(y.terms)
    2
    >>> print(f"{y(0.0):.3g} {y.derivative(0.0, 1):.3g}")
    0.6 2
    >>> print(f"{y.derivative(0.0, 2):.3g}")
    -0.5
    >>> print(SumOfSinusoids()(3.0))        # the zero signal
    0.0
    """

    terms: Sequence[Sinusoid] = field(default_factory=tuple)
    offset: float = 0.0

    def __post_init__(self) -> None:
        terms = tuple(self.terms)
        object.__setattr__(self, "terms", terms)
        try:        # per value, not an array per signal (10^5 agents)
            ok = math.isfinite(self.offset) and all(
                math.isfinite(v) for t in terms
                for v in (t.amplitude, t.frequency, t.phase))
        except TypeError:
            ok = False
        if not ok:
            raise DimensionError("sinusoid amplitudes, frequencies, phases "
                                 "and offsets must be finite numbers")

    @functools.cached_property
    def _a(self):
        """The terms as an array (terms, 3): amplitude, frequency, phase."""
        return np.array([[t.amplitude, t.frequency, t.phase]
                         for t in self.terms], dtype=float).reshape(-1, 3)

    def derivative(self, t: float, k: int = 0) -> float:
        """The k-th time derivative at time ``t`` (scalar).

        Parameters
        ----------
        t : float
            The time (s).
        k : int, optional
            The order of the derivative (0: the signal itself).

        Returns
        -------
        float
        """
        A, w, ph = self._a.T
        val = np.sum(A * w ** k * np.sin(w * t + ph + k * np.pi / 2))
        return val + (self.offset if k == 0 else 0.0)

    __call__ = derivative


def _vector_source(signals, names, name):
    """A static block whose outputs are ``signals``: pairs (SumOfSinusoids,
    derivative order k), evaluated together with one vectorised numpy
    expression (python-control calls it many times per step)."""
    rows, amp, freq, phase, offset = [], [], [], [], np.zeros(len(signals))
    for r, (sig, k) in enumerate(signals):
        for A, w, ph in sig._a:
            rows.append(r)
            amp.append(A * w ** k)
            freq.append(w)
            phase.append(ph + k * np.pi / 2)
        if k == 0:
            offset[r] = sig.offset
    S = np.zeros((len(signals), len(rows)))
    S[rows, np.arange(len(rows))] = 1.0
    amp, freq, phase = (np.array(v, dtype=float) for v in (amp, freq, phase))
    weights = S * amp

    def outfcn(t, x, u, params):
        return weights @ np.sin(freq * t + phase) + offset

    return ct.nlsys(None, outfcn, inputs=0, outputs=names, name=name)


def leader_block(components: Sequence[SumOfSinusoids], name: str = "leader",
                 exosystem: bool = False) -> ct.NonlinearIOSystem:
    """The virtual leader: outputs ``yr[l]``, ``dyr[l]`` and ``ddyr[l]``
    for ``components`` (one `SumOfSinusoids` per output channel); with
    `exosystem`, also its exosystem state ``v0[k]`` (`exosystem_states`,
    the closed form of ``v' = S v``).

    A static block (no inputs, no states); the derivatives are exact.

    Parameters
    ----------
    components : sequence of SumOfSinusoids
        The leader's ``y_r``, one per output channel (m of them).
    name : str, optional
        The system's name.
    exosystem : bool, optional
        Also publish the exosystem state (read by agents as
        ``leader__v0[k]``).

    Returns
    -------
    control.NonlinearIOSystem

    Raises
    ------
    masndo.errors.DimensionError
        If there is no component, or a component is not a
        `SumOfSinusoids` (a bare `Sinusoid` is ``SumOfSinusoids([term])``);
        the components' values were checked when each was made.

    Examples
    --------
    >>> import numpy as np
    >>> from masndo.blocks import Sinusoid, SumOfSinusoids, leader_block
    >>> leader = leader_block([SumOfSinusoids([Sinusoid(1.0, 0.5)]),
    ...                        SumOfSinusoids(offset=2.0)])
    >>> leader.output_labels
    ['yr[0]', 'yr[1]', 'dyr[0]', 'dyr[1]', 'ddyr[0]', 'ddyr[1]']
    >>> print(np.round(leader.output(np.pi, [], []), 3))    # at t = pi
    [ 1.    2.    0.    0.   -0.25  0.  ]
    >>> leader_block([SumOfSinusoids([Sinusoid(1.0, 0.5)])],
    ...              exosystem=True).output_labels
    ['yr[0]', 'dyr[0]', 'ddyr[0]', 'v0[0]', 'v0[1]']
    """
    components = list(components)
    bad = [k for k, c in enumerate(components)
           if not isinstance(c, SumOfSinusoids)]
    if not components or bad:
        raise DimensionError(
            "`components` must be one SumOfSinusoids per output component"
            + (f"; components {bad} are not (found "
               f"{[type(components[k]).__name__ for k in bad]}; a single "
               f"term is SumOfSinusoids([Sinusoid(...)]))" if bad
               else "; found none"))
    m = len(components)
    sigs = [(c, k) for k in range(3) for c in components]
    names = [v for s in LEADER_SIGNALS for v in vec(s, m)]
    if exosystem:
        states = exosystem_states(components)
        sigs += [(c, 0) for c in states]
        names += vec(EXOSYSTEM_SIGNAL, len(states))
    return _vector_source(sigs, names, name)


def exosystem_layout(components: Sequence[SumOfSinusoids]
                     ) -> list[tuple[int, str, int | None]]:
    """The exosystem's states, in order: ``(l, kind, term)`` with kind
    ``"sin"`` / ``"cos"`` (the two states of term ``term`` of component
    l, frequency w != 0) or ``"const"`` (component l's constant: its offset
    plus its w = 0 terms; present when either is non-zero)."""
    rows: list[tuple[int, str, int | None]] = []
    for l, c in enumerate(components):
        for k, t in enumerate(c.terms):
            if t.frequency != 0.0:
                rows += [(l, "sin", k), (l, "cos", k)]
        if c.offset != 0.0 or any(t.frequency == 0.0 and t.amplitude != 0.0
                                  for t in c.terms):
            rows.append((l, "const", None))
    return rows


def exosystem(components: Sequence[SumOfSinusoids]
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The leader's linear exosystem ``v' = S v, y_r = Q v``.

    Each term ``A sin(w t + phi)`` (w != 0) of component l is one
    oscillator of two states, ``(A sin(w t + phi), A cos(w t + phi))``,
    with ``S`` block ``[[0, w], [-w, 0]]`` and a 1 in row l of ``Q`` at
    its first state; component l's offset and its w = 0 terms are one
    constant state (``S`` row zero, ``Q`` 1).  Then ``y_r(t) = Q e^{S t}
    v0`` is the sum of sinusoids exactly.

    Parameters
    ----------
    components : sequence of m `SumOfSinusoids`
        The leader's y_r, component by component.

    Returns
    -------
    S : ndarray (k, k)
    Q : ndarray (m, k)
    v0 : ndarray (k,)
        The state at t = 0.
    """
    rows = exosystem_layout(components)
    k, m = len(rows), len(components)
    S, Q, v0 = np.zeros((k, k)), np.zeros((m, k)), np.zeros(k)
    for r, (l, kind, j) in enumerate(rows):
        c = components[l]
        if kind == "const":
            Q[l, r] = 1.0
            v0[r] = c.offset + sum(t.amplitude * np.sin(t.phase)
                                   for t in c.terms if t.frequency == 0.0)
            continue
        t = c.terms[cast(int, j)]          # an oscillator's term: an int
        if kind == "sin":
            Q[l, r] = 1.0
            S[r, r + 1] = t.frequency
            v0[r] = t.amplitude * np.sin(t.phase)
        else:
            S[r, r - 1] = -t.frequency
            v0[r] = t.amplitude * np.cos(t.phase)
    return S, Q, v0


def exosystem_states(components: Sequence[SumOfSinusoids]
                     ) -> list[SumOfSinusoids]:
    """The exosystem's state ``v(t) = e^{S t} v0`` of `exosystem`, in
    closed form from its ``(S, v0)``: one `SumOfSinusoids` per state.  An
    oscillator's pair ``(a, b)`` of v0 with ``S`` block ``[[0, w], [-w,
    0]]`` is ``(A sin(w t + phi), A cos(w t + phi))``, ``A = hypot(a,
    b)``, ``phi = atan2(a, b)``; a constant state is its v0 entry."""
    S, _, v0 = exosystem(components)
    out = []
    for r, (_, kind, _) in enumerate(exosystem_layout(components)):
        if kind == "const":
            out.append(SumOfSinusoids((), float(v0[r])))
            continue
        s = r if kind == "sin" else r - 1      # the pair's first state
        a, b, w = v0[s], v0[s + 1], S[s, s + 1]
        shift = 0.0 if kind == "sin" else np.pi / 2
        out.append(SumOfSinusoids((Sinusoid(float(np.hypot(a, b)), float(w),
                                            float(np.arctan2(a, b)) + shift),
                                   )))
    return out


def disturbance_block(levels: Sequence[Sequence[SumOfSinusoids]],
                      name: str = "disturbance") -> ct.NonlinearIOSystem:
    """External disturbances ``d1[l]`` to ``dn[l]``.

    ``levels[q-1][l]`` is the `SumOfSinusoids` of component l at level
    q.  A static block (no inputs, no states) whose outputs feed the
    plant's disturbance inputs.

    Parameters
    ----------
    levels : sequence of sequences of SumOfSinusoids
        One sequence per level (n of them), each of m components.
    name : str, optional
        The system's name.

    Returns
    -------
    control.NonlinearIOSystem

    Raises
    ------
    masndo.errors.DimensionError
        If the levels do not all have the same number of components.

    Examples
    --------
    >>> import numpy as np
    >>> from masndo.blocks import Sinusoid, SumOfSinusoids, disturbance_block
    >>> d = disturbance_block([[SumOfSinusoids([Sinusoid(0.2, 3.0)])],
    ...                        [SumOfSinusoids(offset=0.1)]])
    >>> d.output_labels
    ['d1[0]', 'd2[0]']
    >>> print(np.round(d.output(0.5, [], []), 4))
    [0.1995 0.1   ]
    """
    m = len(levels[0])
    if any(len(lv) != m for lv in levels):
        raise DimensionError("every disturbance level must have the same "
                             "number of components")
    sigs = [(c, 0) for lv in levels for c in lv]
    names = [v for q in range(1, len(levels) + 1) for v in vec(f"d{q}", m)]
    return _vector_source(sigs, names, name)
