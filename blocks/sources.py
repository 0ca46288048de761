"""Signal sources: the virtual leader and the external disturbances.

Signals are sums of sinusoids written as data (never code to evaluate)::

    s(t) = offset + sum_k amplitude_k sin(frequency_k t + phase_k)

with frequency in rad/s.  Their time derivatives are exact.
"""

import functools
import math
from dataclasses import dataclass, field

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
    """``amplitude * sin(frequency * t + phase)``."""

    amplitude: float
    frequency: float
    phase: float = 0.0

    @classmethod
    def cos(cls, amplitude, frequency):
        """``amplitude * cos(frequency * t)``."""
        return cls(amplitude, frequency, np.pi / 2)


@dataclass(frozen=True)
class SumOfSinusoids:
    """``offset + sum of terms``; the zero signal by default."""

    terms: tuple = field(default_factory=tuple)
    offset: float = 0.0

    def __post_init__(self):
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

    def derivative(self, t, k=0):
        """The k-th time derivative at time ``t`` (scalar)."""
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


def leader_block(components, name="leader", exosystem=False):
    """The virtual leader: outputs ``yr[l]``, ``dyr[l]`` and ``ddyr[l]``
    for ``components`` (one `SumOfSinusoids` per output channel); with
    `exosystem`, also its exosystem state ``v0[k]`` (`exosystem_states`,
    the closed form of ``v' = S v``)."""
    m = len(components)
    sigs = [(c, k) for k in range(3) for c in components]
    names = [v for s in LEADER_SIGNALS for v in vec(s, m)]
    if exosystem:
        states = exosystem_states(components)
        sigs += [(c, 0) for c in states]
        names += vec(EXOSYSTEM_SIGNAL, len(states))
    return _vector_source(sigs, names, name)


def exosystem_layout(components):
    """The exosystem's states, in order: ``(l, kind, term)`` with kind
    ``"sin"`` / ``"cos"`` (the two states of term ``term`` of component
    l, frequency w != 0) or ``"const"`` (component l's constant: its offset
    plus its w = 0 terms; present when either is non-zero)."""
    rows = []
    for l, c in enumerate(components):
        for k, t in enumerate(c.terms):
            if t.frequency != 0.0:
                rows += [(l, "sin", k), (l, "cos", k)]
        if c.offset != 0.0 or any(t.frequency == 0.0 and t.amplitude != 0.0
                                  for t in c.terms):
            rows.append((l, "const", None))
    return rows


def exosystem(components):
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
        t = c.terms[j]
        if kind == "sin":
            Q[l, r] = 1.0
            S[r, r + 1] = t.frequency
            v0[r] = t.amplitude * np.sin(t.phase)
        else:
            S[r, r - 1] = -t.frequency
            v0[r] = t.amplitude * np.cos(t.phase)
    return S, Q, v0


def exosystem_states(components):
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


def disturbance_block(levels, name="disturbance"):
    """External disturbances ``d1[l]`` to ``dn[l]``.

    ``levels[q-1][l]`` is the `SumOfSinusoids` of component l at level
    q."""
    m = len(levels[0])
    if any(len(lv) != m for lv in levels):
        raise DimensionError("every disturbance level must have the same "
                             "number of components")
    sigs = [(c, 0) for lv in levels for c in lv]
    names = [v for q in range(1, len(levels) + 1) for v in vec(f"d{q}", m)]
    return _vector_source(sigs, names, name)
