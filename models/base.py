"""Symbolic strict-feedback MIMO agent models, defined once.

A model is written once, in SymPy, as the functions of the paper's Eq. (1)::

    dx^q/dt = F^q(xbar^q) + G^q(xbar^q) x^{q+1} + DeltaF^q(xbar^q) + d^q(t),  q < n
    dx^n/dt = F^n(xbar^n) + G^n(xbar^n) u       + DeltaF^n(xbar^n) + d^n(t)
    y = x^1

``F^q`` and ``G^q`` are the *known* (nominal) model used by the observers and
the control laws; ``DeltaF^q`` is the model's uncertainty, which only the plant
sees; ``d^q(t)`` is the external disturbance, an input of the plant.  The
compound disturbance of the paper is ``D^q = DeltaF^q + d^q``.

Everything numerical is generated from that one definition: the plant's
right-hand side (`CompiledModel.rhs`), its exact Jacobians
(`CompiledModel.jacobians`), the per-level ``F^q``/``G^q`` used by observers
and laws, and (in `masndo.fmu`) the exported C code.  SymPy was chosen over
CasADi because one library then gives all three: `sympy.lambdify` for numpy,
`sympy.Matrix.jacobian` for exact Jacobians, and `sympy.printing.c` for
plain C99 with no runtime library.

To define a model, subclass `StrictFeedbackModel`, set the class attributes and
implement `equations`.
"""

from __future__ import annotations

import functools
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np
import numpy.typing as npt
import sympy as sp

from masndo.errors import ModelError

__all__ = ["StrictFeedbackModel", "CompiledModel"]


class StrictFeedbackModel:
    """Abstract base of a strict-feedback MIMO agent model.

    Contract: a subclass sets ``name`` (registry key), ``n`` (order, >= 2),
    ``m`` (outputs), ``s`` (inputs, >= m), ``description`` (one line),
    ``citation``, ``parameters`` (a dict of constant names to default values)
    and implements `equations`.  Everything else is derived.

    The state vector is ordered level by level:
    ``x = (x^1[0], ..., x^1[m-1], x^2[0], ..., x^n[m-1])``.

    A model is instantiated without arguments; `compile` gives its numeric
    functions at given parameter values.

    Attributes
    ----------
    name : str
        The registry key (`masndo.models.MODELS`); None in this base class.
    n : int
        The order (number of levels), >= 2.
    m : int
        The number of outputs (components per level).
    s : int
        The number of inputs, >= m.
    description : str
        One line.
    citation : str
        Where the model comes from.
    parameters : dict of str to float
        The model's constants and their default values.

    Raises
    ------
    masndo.errors.ModelError
        On instantiation, listing every problem, if ``n``, ``m`` or ``s``
        is not a positive int, ``n < 2``, ``s < m`` or ``name`` is not a
        non-empty string.

    Examples
    --------
    A model with one level of velocity damping, ``dx^1/dt = x^2``,
    ``dx^2/dt = -b x^2 + u``:

    >>> import sympy as sp
    >>> from masndo.models import StrictFeedbackModel
    >>> class DampedMass(StrictFeedbackModel):
    ...     name = "damped_mass"
    ...     n, m, s = 2, 1, 1
    ...     parameters = {"b": 0.5}
    ...     def equations(self, x, p):
    ...         F = [sp.zeros(1, 1), -p["b"] * x[1]]
    ...         return F, [sp.eye(1), sp.eye(1)], None
    >>> model = DampedMass()
    >>> model
    <DampedMass 'damped_mass': n=2, m=1, s=1>
    >>> model.compile({"b": 2.0}).rhs([0.0, 1.0], [0.5], [0.0, 0.0])
    array([ 1. , -1.5])
    """

    # a subclass sets them; None on this class only (the instance's
    # `_validate_class` refuses a model that leaves one unset), so an
    # instance's are typed as set
    name: str = None  # type: ignore[assignment]
    n: int = None  # type: ignore[assignment]
    m: int = None  # type: ignore[assignment]
    s: int = None  # type: ignore[assignment]
    description: str = ""
    citation: str = ""
    parameters: dict[str, float] = {}

    def equations(self, x: list[Any], p: dict[str, Any]
                  ) -> tuple[Sequence[Any], Sequence[Any],
                             Sequence[Any] | None]:
        """Return ``(F, G, DeltaF)`` for symbolic states and parameters.

        Parameters
        ----------
        x : list of sympy.Matrix
            ``x[q-1]`` is the (m, 1) column of level-q states ``x^q``.
        p : dict
            Parameter name -> sympy Symbol.

        Returns
        -------
        F : list of n sympy.Matrix, each (m, 1)
        G : list of n sympy.Matrix, (m, m) for q < n and (m, s) for q = n
        DeltaF : list of n sympy.Matrix (m, 1), or None for no uncertainty.
            ``F[q-1]``, ``G[q-1]`` and ``DeltaF[q-1]`` may depend only on
            ``x^1 .. x^q`` and the parameters (strict-feedback form).
        """
        raise NotImplementedError

    # -- derived ---------------------------------------------------------

    def __init__(self) -> None:
        self._validate_class()

    def __repr__(self) -> str:
        return (f"<{type(self).__name__} {self.name!r}: n={self.n}, "
                f"m={self.m}, s={self.s}>")

    @functools.cached_property
    def symbols(self):
        """``(x, u, d, p)``: the sympy symbols of states, inputs,
        external disturbances (level by level, like x) and parameters."""
        x = [sp.Matrix([sp.Symbol(f"x{q}_{l}", real=True)
                        for l in range(self.m)]) for q in range(1, self.n + 1)]
        u = sp.Matrix([sp.Symbol(f"u_{k}", real=True) for k in range(self.s)])
        d = [sp.Matrix([sp.Symbol(f"d{q}_{l}", real=True)
                        for l in range(self.m)]) for q in range(1, self.n + 1)]
        p = {k: sp.Symbol(k, real=True) for k in self.parameters}
        return x, u, d, p

    @functools.cached_property
    def symbolic(self):
        """The validated symbolic definition: a dict with ``F``, ``G``,
        ``DeltaF`` (lists per level) and ``rhs`` (the plant's full
        right-hand side as an (n*m, 1) Matrix), in terms of `symbols`."""
        x, u, d, p = self.symbols
        F, G, dF = self.equations(x, p)
        if dF is None:
            dF = [sp.zeros(self.m, 1) for _ in range(self.n)]
        F = [sp.Matrix(f) for f in F]
        G = [sp.Matrix(g) for g in G]
        dF = [sp.Matrix(f) for f in dF]
        self._validate_equations(F, G, dF, x, p)
        nxt = x[1:] + [u]
        rhs = sp.Matrix.vstack(*[F[q] + G[q] * nxt[q] + dF[q] + d[q]
                                 for q in range(self.n)])
        return {"F": F, "G": G, "DeltaF": dF, "rhs": rhs}

    @functools.cached_property
    def hybrid(self):
        """The `masndo.models.events.HybridForm` of the model (its
        discontinuous ``DeltaF`` terms as event indicators and modes), or
        None if the definition has no discontinuous function."""
        from masndo.models.events import hybrid_form
        return hybrid_form(self)

    @property
    def has_events(self) -> bool:
        """True if the model's definition has discontinuities (``sign``,
        ``Abs``, ``Min``, ``Max``, ``Piecewise``), handled as events."""
        return self.hybrid is not None

    def compile(self, params: Mapping[str, float] | None = None
                ) -> CompiledModel:
        """Numeric functions for the given parameter values (defaults
        otherwise), as a `CompiledModel`.

        One `CompiledModel` per model instance and parameter values is
        kept (a cache), so compiling again is cheap.

        Parameters
        ----------
        params : mapping of str to float, optional
            Values of some of the model's parameters (`parameters`).

        Returns
        -------
        CompiledModel

        Raises
        ------
        masndo.errors.ModelError
            If `params` names an unknown parameter or a value is not
            finite (`parameter_values`), or if `equations` does not give
            a valid strict-feedback definition.
        """
        values = self.parameter_values(params)
        return _compile(self, tuple(sorted(values.items())))

    def parameter_values(self, params: Mapping[str, float] | None = None
                         ) -> dict[str, float]:
        """Defaults updated with ``params``; unknown names are refused.

        Parameters
        ----------
        params : mapping of str to float, optional
            Values of some of the model's parameters.

        Returns
        -------
        dict of str to float
            Every parameter of the model, as a float.

        Raises
        ------
        masndo.errors.ModelError
            If `params` names a parameter the model does not have, or a
            value is not finite.
        """
        params = dict(params or {})
        unknown = sorted(set(params) - set(self.parameters))
        if unknown:
            raise ModelError(
                f"model {self.name!r}: unknown parameter(s) {unknown}; "
                f"known parameters are {sorted(self.parameters)}")
        values = {k: float(v) for k, v in self.parameters.items()}
        for k, v in params.items():
            v = float(v)
            if not np.isfinite(v):
                raise ModelError(f"model {self.name!r}: parameter {k!r} "
                                 f"must be finite, got {v}")
            values[k] = v
        return values

    # -- checks ----------------------------------------------------------

    def _validate_class(self):
        problems = []
        for attr in ("n", "m", "s"):
            v = getattr(self, attr)
            if not isinstance(v, int) or v < 1:
                problems.append(f"`{attr}` must be a positive int, got {v!r}")
        if not problems:
            if self.n < 2:
                problems.append(f"`n` must be >= 2 (the scheme needs at "
                                f"least one virtual law), got {self.n}")
            if self.s < self.m:
                problems.append(f"`s` (inputs) must be >= `m` (outputs) so "
                                f"that G^n has full row rank, got s={self.s} "
                                f"< m={self.m}")
        if not isinstance(self.name, str) or not self.name:
            problems.append("`name` must be a non-empty string")
        if problems:
            raise ModelError(problems,
                             header=f"model class {type(self).__name__}:")

    def _validate_equations(self, F, G, dF, x, p):
        problems = []
        n, m, s = self.n, self.m, self.s
        for name, lst in (("F", F), ("G", G), ("DeltaF", dF)):
            if len(lst) != n:
                problems.append(f"{name} must have n={n} levels, got "
                                f"{len(lst)}")
        if problems:
            raise ModelError(problems, header=f"model {self.name!r}:")
        allowed = set(p.values())
        for q in range(n):
            allowed |= set(x[q])
            want_g = (m, m) if q < n - 1 else (m, s)
            for name, expr, shape in (("F", F[q], (m, 1)),
                                      ("G", G[q], want_g),
                                      ("DeltaF", dF[q], (m, 1))):
                if expr.shape != shape:
                    problems.append(f"{name}^{q + 1} must have shape {shape},"
                                    f" got {expr.shape}")
                    continue
                extra = expr.free_symbols - allowed
                if extra:
                    problems.append(
                        f"{name}^{q + 1} depends on {sorted(map(str, extra))}"
                        f"; in strict-feedback form it may depend only on "
                        f"x^1..x^{q + 1} and the parameters")
        if problems:
            raise ModelError(problems, header=f"model {self.name!r}:")


class CompiledModel:
    """Numeric functions of a model at fixed parameter values.

    All functions take flat numpy arrays: ``xbar`` is the states of levels
    1..q concatenated, ``x`` all n*m states, ``u`` (s,), ``d`` (n*m,).

    For a model with events (``has_events``), the plant's functions
    (`rhs`, `DeltaF`, `jacobians`, `DeltaF_jacobian`) are those of its
    hybrid form (`masndo.models.events`) and take the ``modes``, shape
    (`n_indicators`,); without them they use ``modes_at`` the given state
    (``sign`` of the indicators there), which equals the original
    definition away from the switching surfaces.  ``F`` and ``G`` are
    smooth for every model.

    `StrictFeedbackModel.compile` is the usual way to get one: it checks
    the values and keeps one instance per model and values.

    Parameters
    ----------
    model : StrictFeedbackModel
        The model (an instance).
    values : mapping of str to float, or iterable of (str, float) pairs
        A value for every parameter of `model`, used as given (not
        checked; a missing one raises `KeyError`).

    Attributes
    ----------
    model : StrictFeedbackModel
        The model.
    params : dict of str to float
        The parameter values.
    n, m, s : int
        The model's order, number of outputs and number of inputs.
    has_events : bool
        Whether the model has events (`StrictFeedbackModel.has_events`).
    n_indicators : int
        The number of event indicators (0 without events).

    Raises
    ------
    masndo.errors.ModelError
        If the model's `StrictFeedbackModel.equations` do not give a
        valid strict-feedback definition (wrong number of levels or
        shapes, or a dependence that is not in strict-feedback form).

    Examples
    --------
    >>> import numpy as np
    >>> from masndo.models import CompiledModel, get_model
    >>> cm = CompiledModel(get_model("paper"), {"c": 0.1})
    >>> cm.n, cm.m, cm.s, cm.has_events
    (2, 2, 2, False)
    >>> x = np.array([0.5, 1.0, 0.2, 0.3])
    >>> print(np.round(cm.F(1, x[:2]), 4))
    [0.2397 1.    ]
    >>> cm.G(2, x)
    array([[1., 0.],
           [0., 1.]])
    >>> print(np.round(cm.rhs(x, np.zeros(2), np.zeros(4)), 4))
    [0.4397 1.3    0.008  0.0523]
    """

    def __init__(self, model: StrictFeedbackModel,
                 values: Mapping[str, float] | Iterable[tuple[str, float]]
                 ) -> None:
        self.model = model
        self.params: dict[str, float] = dict(values)
        self.n, self.m, self.s = model.n, model.m, model.s
        fns = _functions(model)
        self.has_events = fns.has_events
        self.n_indicators = fns.n_indicators
        pv = tuple(float(self.params[k]) for k in fns.names)

        def bind(fn):
            return functools.partial(_call_with, fn, pv)
        self._F = [bind(f) for f in fns.F]
        self._G = [bind(f) for f in fns.G]
        self._dF = [bind(f) for f in fns.dF]
        self._rhs, self._jac = bind(fns.rhs), bind(fns.jac)
        self._dF_jac = bind(fns.dF_jac)
        if fns.has_events:
            self._z = bind(fns.z)
            self._level_modes = [bind(f) for f in fns.level_modes]
        # A G^q free of the states (the common case) is inverted once, here.
        self._Ginv = [
            _right_inverse(self._G[q](np.zeros((q + 1) * self.m)))
            if const else None for q, const in enumerate(fns.G_constant)]

    # -- events ----------------------------------------------------------

    def indicators(self, x: npt.ArrayLike) -> np.ndarray:
        """The event indicators ``z(x)``, shape (`n_indicators`,); empty
        for a model without events."""
        if not self.has_events:
            return np.zeros(0)
        return self._z(x).reshape(-1)

    def modes_at(self, x: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """The modes the mode rule gives at state `x`: ``sign(z(x))`` in
        {-1.0, 0.0, 1.0}, shape (`n_indicators`,)."""
        return _sign(self.indicators(x))

    def _modes(self, x, modes):
        if modes is None:
            return self.modes_at(x)
        return np.asarray(modes, dtype=float).reshape(self.n_indicators)

    # -- the model's functions -------------------------------------------

    def F(self, q: int, xbar: npt.ArrayLike) -> np.ndarray:
        """``F^q(xbar^q)``, shape (m,); ``q`` is 1-based."""
        return self._F[q - 1](xbar).reshape(-1)

    def G(self, q: int, xbar: npt.ArrayLike) -> np.ndarray:
        """``G^q(xbar^q)``, shape (m, m) for q < n, (m, s) for q = n."""
        return self._G[q - 1](xbar)

    def solve_G(self, q: int, xbar: npt.ArrayLike,
                rhs: np.ndarray) -> np.ndarray:
        """``(G^q)^{-1} rhs`` for q < n, ``(G^n)^+ rhs`` for q = n, with
        ``G^+ = G^T (G G^T)^{-1}``; shape (m,) or (s,)."""
        Ginv = self._Ginv[q - 1]
        if Ginv is not None:
            return Ginv @ rhs
        G = self._G[q - 1](xbar)
        if q < self.n:
            return np.linalg.solve(G, rhs)
        return G.T @ np.linalg.solve(G @ G.T, rhs)

    def DeltaF(self, q: int, xbar: npt.ArrayLike,
               modes: npt.ArrayLike | None = None) -> np.ndarray:
        """The uncertainty ``DeltaF^q(xbar^q)``, shape (m,); for a model
        with events at ``modes`` (those at ``xbar`` if None)."""
        if not self.has_events:
            return self._dF[q - 1](xbar).reshape(-1)
        if modes is None:
            modes = _sign(self._level_modes[q - 1](xbar).reshape(-1))
        return self._dF[q - 1](xbar, modes).reshape(-1)

    def rhs(self, x: npt.ArrayLike, u: npt.ArrayLike, d: npt.ArrayLike,
            modes: npt.ArrayLike | None = None) -> np.ndarray:
        """The plant's right-hand side, shape (n*m,); for a model with
        events at ``modes`` (those at ``x`` if None)."""
        if not self.has_events:
            return self._rhs(x, u, d).reshape(-1)
        return self._rhs(x, u, d, self._modes(x, modes)).reshape(-1)

    def DeltaF_jacobian(self, x: npt.ArrayLike,
                        modes: npt.ArrayLike | None = None
                        ) -> np.ndarray:
        """Exact ``d(DeltaF^1, ..., DeltaF^n)/dx``, shape (n*m, n*m) (at
        fixed ``modes`` for a model with events)."""
        if not self.has_events:
            return self._dF_jac(x)
        return self._dF_jac(x, self._modes(x, modes))

    def jacobians(self, x: npt.ArrayLike, u: npt.ArrayLike,
                  modes: npt.ArrayLike | None = None
                  ) -> tuple[np.ndarray, np.ndarray]:
        """Exact ``(df/dx, df/du)``; ``df/dd`` is the identity (at fixed
        ``modes`` for a model with events)."""
        if not self.has_events:
            J = self._jac(x, u)
        else:
            J = self._jac(x, u, self._modes(x, modes))
        nx = self.n * self.m
        return J[:, :nx], J[:, nx:]


def _sign(z):
    """The mode rule: ``sign(z)`` as floats, with ``-0.0`` as ``0.0``."""
    return np.sign(np.asarray(z, dtype=float)) + 0.0


@functools.lru_cache(maxsize=256)
def _compile(model, values):
    return CompiledModel(model, values)


class _Functions:
    """A model's numeric functions with its parameters as the last
    argument (lambdified once per model; `CompiledModel` binds values)."""

    def __init__(self, model):
        sym = model.symbolic
        hyb = model.hybrid
        x, u, d, p = model.symbols
        self.names = sorted(model.parameters)
        psyms = [p[k] for k in self.names]
        pset = set(psyms)
        self.has_events = hyb is not None
        self.n_indicators = hyb.n_indicators if hyb is not None else 0
        xflat = [xi for xq in x for xi in xq]
        dflat = [di for dq in d for di in dq]
        u = list(u)
        modes = list(hyb.modes) if hyb is not None else []
        extra = [modes] if hyb is not None else []
        self.F, self.G, self.dF, self.G_constant = [], [], [], []
        self.level_modes = []
        z = None
        if hyb is not None:
            z = sp.Matrix(list(hyb.indicators))
            self.z = _lambdify([xflat, psyms], z)
        for q in range(model.n):
            xbar = xflat[:(q + 1) * model.m]
            G = sym["G"][q]
            self.F.append(_lambdify([xbar, psyms], sym["F"][q]))
            self.G.append(_lambdify([xbar, psyms], G))
            self.G_constant.append(G.free_symbols <= pset)
            dFq = hyb.DeltaF[q] if hyb is not None else sym["DeltaF"][q]
            self.dF.append(_lambdify([xbar] + extra + [psyms], dFq))
            if hyb is not None:
                # the indicators level q's DeltaF uses (functions of
                # xbar^q; the others are not needed there and are left 0)
                used = dFq.free_symbols
                zq = sp.Matrix([z[k] if modes[k] in used else sp.S.Zero
                                for k in range(len(modes))])
                self.level_modes.append(_lambdify([xbar, psyms], zq))
        rhs = hyb.rhs if hyb is not None else sym["rhs"]
        self.rhs = _lambdify([xflat, u, dflat] + extra + [psyms], rhs)
        self.jac = _lambdify(
            [xflat, u] + extra + [psyms],
            sp.Matrix.hstack(rhs.jacobian(xflat), rhs.jacobian(u)))
        dF = sp.Matrix.vstack(*[(hyb.DeltaF[q] if hyb is not None
                                 else sym["DeltaF"][q])
                                for q in range(model.n)])
        self.dF_jac = _lambdify([xflat] + extra + [psyms],
                                dF.jacobian(xflat))


@functools.lru_cache(maxsize=64)
def _functions(model):
    return _Functions(model)


def _call_with(fn, params, *arrays):
    return fn(*arrays, params)


def _right_inverse(G):
    """``G^{-1}`` of a square G, ``G^T (G G^T)^{-1}`` otherwise."""
    if G.shape[0] == G.shape[1]:
        return np.linalg.inv(G)
    return G.T @ np.linalg.inv(G @ G.T)


def _lambdify(args, expr):
    """A fast numpy function of flat array arguments returning a 2-D array.

    Constant entries are broadcast correctly (sympy returns plain numbers
    for them, which ``np.array`` handles)."""
    fn = sp.lambdify(args, expr, modules="numpy", cse=True)
    shape = expr.shape

    def wrapped(*arrays):
        # float, unless the arguments are complex (complex-step Jacobians)
        out = np.asarray(fn(*arrays))
        if not np.iscomplexobj(out):
            out = out.astype(float, copy=False)
        return out.reshape(shape)

    return wrapped
