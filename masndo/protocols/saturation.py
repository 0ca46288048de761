"""Input saturation ``|u_k| <= u_max_k``: the one switching function the
generator itself adds to a protocol's definition.

An agent with `masndo.Agent.u_max` gets its controller's final output
wrapped, entry by entry, in `Saturation` (``u_k = sat(v_k, umax_k) =
min(max(v_k, -umax_k), umax_k)``, `masndo.protocols.AgentDefinition` with
``saturate=True``), with the bound a designed gain ``umax`` (python-control
parameter ``A1_umax``).  Everything numerical is generated from that one
definition, so the plant, the observer of the last level (it reads the
applied ``u``) and the logged ``u`` see the saturated input on every path.
`Saturation` prints itself for each of them:

* ``numpy.clip(v, -m, m)`` for `sympy.lambdify` and the fused loop's numpy
  backend (NumPyPrinter);
* ``min(max(v, -m), m)`` for the numba kernels (PythonCodePrinter);
* ``masndo_sat(v, m)`` in C (C99CodePrinter; `C_HELPER` defines it, a NaN
  passes through as in the other two);

and its derivative with respect to ``v`` is `SaturationSlope`, 1 inside
(``|v| < m``) and 0 outside, so the exact Jacobians of the generated blocks
(and `masndo.analysis.linearize_along`) hold the saturated channels' zero
gain.

Why this function, when a protocol's own blocks may not switch
(``_NONSMOOTH`` in `masndo.protocols.base`): the saturation is a Lipschitz-
continuous function of the controller's states, with no reset and no
discontinuity, so the closed loop's right-hand side stays Lipschitz and
the solutions are unique and continuous; the adaptive solvers' step
control copes with the kinks in the derivative (it shortens or rejects
the steps where a channel enters or leaves the bound).  The instants at
which a channel saturates are not located as events: no path stops there.
"""

import numpy as np
import sympy as sp

from masndo.errors import DimensionError

__all__ = ["Saturation", "SaturationSlope", "saturate", "bound_values",
           "check_u_max", "u_max_trouble", "uses_saturation", "GAIN",
           "C_HELPER", "LARGEST"]

#: The name of the bound's gain (python-control parameter ``A1_umax``).
GAIN = "umax"

#: The value an unbounded channel (``inf``) takes in the generated code:
#: the largest float, so ``min(max(v, -LARGEST), LARGEST) = v`` for every
#: finite v, and FMU parameter start values stay finite numbers.
LARGEST = float(np.finfo(float).max)

#: The C definition `Saturation` prints calls to (guarded, so several
#: kernels of one source may each carry it).
C_HELPER = """\
#ifndef MASNDO_SAT_DEFINED
#define MASNDO_SAT_DEFINED
/* |u| <= m: the input saturation (masndo.protocols.saturation); NaN passes */
static double masndo_sat(double v, double m)
{
    return v > m ? m : (v < -m ? -m : v);
}
static double masndo_sat_slope(double v, double m)
{
    return fabs(v) < m ? 1.0 : 0.0;
}
#endif
"""


class Saturation(sp.Function):
    """``sat(v, m) = min(max(v, -m), m)``, the saturation of one input
    channel at bound ``m > 0``.

    Its derivative in ``v`` is `SaturationSlope` (0/1), in ``m`` the sign
    of ``v`` outside the bound (0 inside).
    """

    nargs = 2
    is_real = True

    @classmethod
    def eval(cls, v, m):
        if v.is_number and m.is_number:
            return sp.Min(sp.Max(v, -m), m)
        return None

    def fdiff(self, argindex=1):
        v, m = self.args
        if argindex == 1:
            return SaturationSlope(v, m)
        if argindex == 2:       # +-1 outside the bound, 0 inside
            return (self - v * SaturationSlope(v, m)) / m
        raise sp.ArgumentIndexError(self, argindex)

    def _numpycode(self, printer):
        v, m = (printer._print(a) for a in self.args)
        return f"{printer._module_format('numpy.clip')}({v}, -({m}), {m})"

    def _pythoncode(self, printer):
        v, m = (printer._print(a) for a in self.args)
        return f"min(max({v}, -({m})), {m})"

    def _ccode(self, printer):
        v, m = (printer._print(a) for a in self.args)
        return f"masndo_sat({v}, {m})"


class SaturationSlope(sp.Function):
    """``d sat(v, m) / dv``: 1 for ``|v| < m``, 0 outside (the value at
    ``|v| = m``, where the derivative does not exist, is 0)."""

    nargs = 2
    is_real = True

    @classmethod
    def eval(cls, v, m):
        if v.is_number and m.is_number:
            return sp.Integer(1) if abs(v) < m else sp.Integer(0)
        return None

    def fdiff(self, argindex=1):
        if argindex in (1, 2):
            return sp.Integer(0)
        raise sp.ArgumentIndexError(self, argindex)

    def _numpycode(self, printer):
        v, m = (printer._print(a) for a in self.args)
        np_ = printer._module_format("numpy")
        return (f"{np_}.where({np_}.abs({v}) < {m}, 1.0, 0.0)")

    def _pythoncode(self, printer):
        v, m = (printer._print(a) for a in self.args)
        return f"(1.0 if abs({v}) < {m} else 0.0)"

    def _ccode(self, printer):
        v, m = (printer._print(a) for a in self.args)
        return f"masndo_sat_slope({v}, {m})"


def saturate(expr, bound):
    """`expr` (an (s, 1) Matrix) saturated entry by entry at `bound` (the
    (s, 1) Matrix of the ``umax`` gain's symbols)."""
    expr = sp.Matrix(expr)
    return sp.Matrix([Saturation(expr[k], bound[k])
                      for k in range(expr.rows)])


def uses_saturation(exprs):
    """Whether any of the expressions `exprs` calls `Saturation`."""
    return any(sp.sympify(e).has(Saturation, SaturationSlope)
               for e in exprs)


def u_max_trouble(value, s=None):
    """Why `value` is not an input bound for `s` channels (`check_u_max`),
    as a rule, or None; `s` None (the model unknown) checks the entries
    only."""
    from masndo.blocks.gains import _not_numeric
    count = f"{s} numbers (one per input channel)" if s is not None else \
        "one number per input channel"
    rule = (f"must be a number (every input channel) or {count}, each "
            f"> 0 (inf: that channel unbounded)")
    if _not_numeric(value):
        return rule
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        return rule
    if a.ndim > 1 or (s is not None and a.ndim == 1 and a.shape != (s,)):
        return rule + f", not of shape {a.shape}"
    if a.size == 0 or np.any(np.isnan(a)) or np.any(a <= 0):
        return rule
    return None


def check_u_max(value, s, where):
    """`value` as an agent's input bound: None (no saturation), a number
    (every channel) or `s` numbers (one per channel), each > 0; ``inf``
    leaves a channel unbounded.  Returns None or an (s,) float array
    (``inf`` kept); anything else is refused with one `DimensionError`
    naming `where`, the rule and the value."""
    if value is None:
        return None
    trouble = u_max_trouble(value, s)
    if trouble is not None:
        raise DimensionError(f"`{where}` {trouble}; found {value!r}")
    a = np.asarray(value, dtype=float)
    return np.full(s, float(a)) if a.ndim == 0 else a.copy()


def bound_values(value, s, where):
    """`check_u_max` of `value`, with ``inf`` replaced by `LARGEST`: the
    ``umax`` gain's value as the generated code reads it."""
    a = check_u_max(value, s, where)
    if a is None:
        raise DimensionError(f"`{where}` must be given (a number or {s} "
                             f"numbers, each > 0)")
    return np.where(np.isinf(a), LARGEST, a)
