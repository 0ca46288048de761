"""Linearisation of the closed loop and its blocks along a trajectory.

`linearize_along(sys, response, timepts)` takes, at each time t_k, the
operating point ``(x(t_k), u(t_k), t_k)`` of a simulated response and
returns the linearisation there, as a `Linearization`: a sequence of named
`control.StateSpace` models (python-control's own tools apply to each) that
also holds the stacked arrays ``A (K, n, n)``, ``B``, ``C``, ``D`` and can
simulate a small perturbation as a linear time-varying system.

`sys` is the closed loop (a `ClosedLoop` or its ``system``), one of its
blocks (``loop.blocks["A1"]["ndo1"]``, or its name ``"A1_ndo1"``), or an
interconnect of some of its blocks (``loop.agent_subsystem("A1")``: one
agent with its neighbours' and the leader's signals as inputs); the
operating point of a block or part is its states and the signals the loop
feeds it at t_k.  A standalone system with its own
``control.input_output_response`` is linearised at that response's states
and inputs.  A `masndo.fast.fused.FusedLoop` (or the loop of a fused run)
is linearised by its own exact Jacobian, generated from its programs
(`masndo.fast.compiled.jacobian`), along a fused or an interconnect run
of its network (states found by their labels), with the interconnect's
names and order (`FusedSystem`).

The closed loop's Jacobian is assembled from its blocks' Jacobians
(`masndo.blocks.jacobian.block_jacobian`: exact, directional derivative,
complex step, or central difference, reported per block in
``Linearization.methods``) and the interconnection, never by differencing
the whole loop.  With block matrices ``A_b, B_b, C_b, D_b`` (block
diagonal), internal inputs ``u_i = M y_i + N w`` (python-control's
``connect_map`` M and ``input_map`` N) and outputs ``y = P1 y_i + P2 u_i``
(``output_map``):

    S = (I - M D_b)^-1,  du_i = S (M C_b dx + N dw)
    A = A_b + B_b S M C_b          B = B_b S N
    C = P1 (C_b + D_b S M C_b) + P2 S M C_b
    D = P1 D_b S N + P2 S N
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping, Sequence
from typing import TYPE_CHECKING, Any, cast, overload

import numpy as np
import numpy.typing as npt
import control as ct
from scipy.integrate import solve_ivp

from masndo.blocks.jacobian import block_jacobian
from masndo.protocols.params import check_names
from masndo.errors import (DimensionError, SettingsError, SimulationError,
                           UnknownNameError)
from masndo import control_adapter as _ct
from masndo.fast.threads import blas_threads

if TYPE_CHECKING:
    from masndo.fast.compiled.jacobian import FusedJacobian
    from masndo.fast.fused import FusedLoop
    from masndo.loop.closed_loop import ClosedLoop
    from masndo.loop.simulate import SimulationResult

__all__ = ["linearize_along", "linearize_at", "Linearization",
           "loop_jacobian"]


def loop_jacobian(system: ct.InterconnectedSystem, t: float,
                  x: npt.ArrayLike, w: npt.ArrayLike, method: str = "auto",
                  params: Mapping[str, npt.ArrayLike] | None = None
                  ) -> tuple[npt.NDArray[np.float64],
                             npt.NDArray[np.float64],
                             npt.NDArray[np.float64],
                             npt.NDArray[np.float64], dict[str, str]]:
    """``(A, B, C, D, methods)`` of an interconnected system at ``(t, x,
    w)``, assembled from its blocks (module docstring); ``methods`` maps
    each block's name to how it was linearised.

    The blocks are evaluated at their current python-control parameters
    (those of the last run); `params` (python-control's names, ``C1``,
    ``A1_C1``) sets them first, as a run with `params` does (the blocks
    keep them).

    Parameters
    ----------
    system : control.InterconnectedSystem
        The closed loop's system (``ClosedLoop.system``) or an
        interconnect of some of its blocks.
    t : float
        The time.
    x : array_like (nstates,)
        The system's state.
    w : array_like (ninputs,)
        The system's inputs.
    method : {'auto', 'central-difference'}, optional
        How each block is linearised
        (`masndo.blocks.jacobian.block_jacobian`).
    params : mapping of str to array_like, optional
        python-control parameters to set first.

    Returns
    -------
    A, B, C, D : ndarray
        The system's Jacobians, (nstates, nstates), (nstates, ninputs),
        (noutputs, nstates) and (noutputs, ninputs).
    methods : dict of str to str
        ``{block name: method}`` (``"exact"``, ``"complex-step"``, ...).

    Raises
    ------
    SettingsError
        If a name of `params` is not a parameter of `system`, or `method`
        is not one of the methods.

    Examples
    --------
    >>> import masndo
    >>> import numpy as np
    >>> from masndo.analysis.linearize import loop_jacobian
    >>> sys = masndo.load_scenario("paper").network.closed_loop().system
    >>> A, B, C, D, methods = loop_jacobian(
    ...     sys, 0.0, np.zeros(sys.nstates), np.zeros(sys.ninputs))
    >>> A.shape, B.shape, C.shape, D.shape
    ((40, 40), (40, 16), (98, 40), (98, 16))
    >>> methods["A1_ndo1"]
    'exact'
    """
    if params is not None:
        check_names(system.params, params, f"system {system.name!r}")
        _ct.update_params(system, params)
    fast = _one_pass(system)
    ulist, _ = fast.signals(t, x, w) if fast else \
        _ct.static_io(system, t, x, w)
    return _assemble(system, t, x, ulist, method)


def _one_pass(system):
    from masndo.loop.onepass import one_pass_or_none
    return one_pass_or_none(system)


def _assemble(system, t, x, ulist, method="auto"):
    syslist = system.syslist
    nx, ni = system.nstates, system.connect_map.shape[0]
    no = system.connect_map.shape[1]
    Ab, Bb = np.zeros((nx, nx)), np.zeros((nx, ni))
    Cb, Db = np.zeros((no, nx)), np.zeros((no, ni))
    methods = {}
    for k, sys in enumerate(syslist):
        xs = slice(system.state_offset[k], system.state_offset[k] + sys.nstates)
        us = slice(system.input_offset[k], system.input_offset[k] + sys.ninputs)
        ys = slice(system.output_offset[k],
                   system.output_offset[k] + sys.noutputs)
        A, B, C, D, how = block_jacobian(sys, t, x[xs], ulist[us], method)
        Ab[xs, xs], Bb[xs, us], Cb[ys, xs], Db[ys, us] = A, B, C, D
        methods[sys.name] = how
    M = np.asarray(system.connect_map)
    N = np.asarray(system.input_map)
    P = np.asarray(system.output_map)
    P1, P2 = P[:, :no], P[:, no:]
    SX = np.linalg.solve(np.eye(ni) - M @ Db, np.hstack([M @ Cb, N]))
    SMC, SN = SX[:, :nx], SX[:, nx:]
    A = Ab + Bb @ SMC
    B = Bb @ SN
    C = P1 @ (Cb + Db @ SMC) + P2 @ SMC
    D = P1 @ (Db @ SN) + P2 @ SN
    return A, B, C, D, methods


def linearize_at(sys: ct.InputOutputSystem, t: float, x: npt.ArrayLike,
                 u: npt.ArrayLike, method: str = "auto",
                 params: Mapping[str, npt.ArrayLike] | None = None
                 ) -> ct.StateSpace:
    """The linearisation of `sys` at ``(t, x, u)`` as a named
    `control.StateSpace` (a block's own Jacobians, or the assembled ones of
    an interconnected system), at its current python-control parameters,
    or at `params` (set first, as `loop_jacobian`).

    Parameters
    ----------
    sys : control.InputOutputSystem
        A block of a closed loop, or an interconnected system.
    t : float
        The time.
    x : array_like (nstates,)
        The state.
    u : array_like (ninputs,)
        The inputs.
    method : {'auto', 'central-difference'}, optional
        As `masndo.blocks.jacobian.block_jacobian`.
    params : mapping of str to array_like, optional
        python-control parameters to set first (the system keeps them).

    Returns
    -------
    control.StateSpace
        With the system's name, signal and state names and time base.

    Raises
    ------
    SettingsError
        If a name of `params` is not a parameter of `sys`, or `method` is
        not one of the methods.

    Examples
    --------
    >>> import masndo
    >>> import numpy as np
    >>> from masndo.analysis.linearize import linearize_at
    >>> loop = masndo.load_scenario("paper").network.closed_loop()
    >>> ndo = loop.blocks["A1"]["ndo1"]
    >>> ss = linearize_at(ndo, 0.0, np.zeros(ndo.nstates),
    ...                   np.zeros(ndo.ninputs))
    >>> ss.name, ss.nstates, ss.ninputs
    ('A1_ndo1', 2, 4)
    >>> print(np.diag(ss.A))
    [-0.8 -0.8]
    """
    if params is not None:
        check_names(sys.params, params, f"system {sys.name!r}")
        _ct.update_params(sys, params)
    A, B, C, D, _ = _jacobian(sys, t, np.asarray(x, float),
                              np.asarray(u, float), method)
    return _named(sys, A, B, C, D)


def _jacobian(sys, t, x, u, method):
    if isinstance(sys, ct.InterconnectedSystem):
        return loop_jacobian(sys, t, x, u, method)
    A, B, C, D, how = block_jacobian(sys, t, x, u, method)
    return A, B, C, D, {sys.name: how}


def _named(sys, A, B, C, D):
    return ct.ss(A, B, C, D, inputs=list(sys.input_labels),
                 outputs=list(sys.output_labels),
                 states=list(sys.state_labels), name=sys.name,
                 dt=sys.dt)


class Linearization(Sequence):
    """Linearisations of one system at the times ``t_k`` of a trajectory.

    A sequence of `control.StateSpace` (``lin[k]``; signal and state names
    are the system's), with the stacked matrices for numerical work.
    `linearize_along` makes it; each parameter is kept as the attribute
    of the same name (`times` and A to D as arrays).

    Parameters
    ----------
    system : control.InputOutputSystem or FusedSystem
        The system linearised (for a fused loop, `FusedSystem`: the
        interconnect's names).
    times : array_like (K,)
        The times t_k.
    A, B, C, D : array_like (K, n, n), (K, n, p), (K, q, n), (K, q, p)
        The matrices at each t_k.
    states, inputs, outputs : ndarray (K, n), (K, p), (K, q)
        The operating points (outputs from the nonlinear system).
    methods : dict of str to str
        ``{block name: method}`` (see `masndo.blocks.jacobian`).

    Raises
    ------
    SettingsError
        `matrices_at`: a `t` outside `times`, or a `which` that is empty
        or names a matrix not among ``"ABCD"``; `simulate`: fewer than two
        times, a discrete-time system, or `timepts` outside `times`.
    SimulationError
        `simulate`: if the integration of the linear time-varying model
        fails.
    IndexError
        ``lin[k]``: a `k` out of range.
    ValueError
        `simulate`: a `dx0` that is not n numbers, or a `du` whose value
        is not p numbers.
    OSError
        `save`: a `path` that cannot be written (e.g. in a folder that
        does not exist).

    Examples
    --------
    >>> import masndo
    >>> import numpy as np
    >>> from masndo.analysis.linearize import linearize_along
    >>> res = masndo.simulate(masndo.load_scenario("paper").network,
    ...                       horizon=0.1, t_after=0.05)
    >>> lin = linearize_along(res.loop, res, timepts=[0.0, 0.05, 0.1])
    >>> len(lin), lin.A.shape, lin.states.shape
    (3, (3, 40, 40), (3, 40))
    >>> lin[0].name, lin.state_labels[0]
    ('closed_loop', 'A1_plant_x1[0]')
    >>> print(np.round(lin.eigenvalues().real.max(axis=1), 3))
    [-0.8 -0.8 -0.8]
    >>> A, = lin.matrices_at(0.025, "A")
    >>> A.shape
    (40, 40)
    >>> lin.simulate(np.full(40, 1e-3)).outputs.shape
    (98, 3)
    """

    def __init__(self, system: ct.InputOutputSystem | FusedSystem,
                 times: npt.ArrayLike, A: npt.ArrayLike, B: npt.ArrayLike,
                 C: npt.ArrayLike, D: npt.ArrayLike,
                 states: npt.NDArray[np.float64],
                 inputs: npt.NDArray[np.float64],
                 outputs: npt.NDArray[np.float64],
                 methods: dict[str, str]) -> None:
        self.system = system
        self.times = np.asarray(times, float)
        self.A, self.B, self.C, self.D = map(np.asarray, (A, B, C, D))
        self.states, self.inputs, self.outputs = states, inputs, outputs
        self.methods = methods
        self._cache: dict[int, ct.StateSpace] = {}
        self._slopes: dict[str, npt.NDArray[np.float64]] = {}

    def __len__(self) -> int:
        return len(self.times)

    @overload
    def __getitem__(self, k: int) -> ct.StateSpace: ...

    @overload
    def __getitem__(self, k: slice) -> list[ct.StateSpace]: ...

    def __getitem__(self, k: int | slice
                    ) -> ct.StateSpace | list[ct.StateSpace]:
        if isinstance(k, slice):
            return [self[i] for i in range(*k.indices(len(self)))]
        k = range(len(self))[k]
        if k not in self._cache:
            self._cache[k] = _named(self.system, self.A[k], self.B[k],
                                    self.C[k], self.D[k])
        return self._cache[k]

    @property
    def state_labels(self) -> list[str]:
        """The system's state names."""
        return list(self.system.state_labels)

    @property
    def input_labels(self) -> list[str]:
        """The system's input names."""
        return list(self.system.input_labels)

    @property
    def output_labels(self) -> list[str]:
        """The system's output names."""
        return list(self.system.output_labels)

    def save(self, path: str | os.PathLike[str]
             ) -> str | os.PathLike[str]:
        """Write the stacked matrices, operating points, times, labels and
        methods to an ``.npz`` file (`numpy.load` reads it back).

        Parameters
        ----------
        path : str or path-like
            The file (`numpy.savez_compressed` adds ``.npz`` to a name
            without it).

        Returns
        -------
        str or path-like
            `path`, as given.
        """
        np.savez_compressed(
            path, times=self.times, A=self.A, B=self.B, C=self.C, D=self.D,
            states=self.states, inputs=self.inputs, outputs=self.outputs,
            state_labels=np.array(self.state_labels),
            input_labels=np.array(self.input_labels),
            output_labels=np.array(self.output_labels),
            blocks=np.array(list(self.methods)),
            methods=np.array(list(self.methods.values())))
        return path

    def eigenvalues(self) -> npt.NDArray[np.complex128]:
        """Frozen-time eigenvalues of A(t_k), shape (K, n), each row
        sorted by decreasing real part."""
        ev = np.linalg.eigvals(self.A)
        order = np.argsort(-ev.real, axis=1)
        return np.take_along_axis(ev, order, axis=1)

    def matrices_at(self, t: float, which: str = "ABCD"
                    ) -> tuple[npt.NDArray[np.float64], ...]:
        """The matrices `which` at time `t`, linear in t between the t_k
        (the linear time-varying model `simulate` integrates):
        ``M_k + (t - t_k) dM_k``, the slopes ``dM_k`` of each interval
        computed once.

        Parameters
        ----------
        t : float
            A time within `times`.
        which : str
            The matrices to return, in this order (``"A"``: A alone).

        Returns
        -------
        tuple of arrays
        """
        if not which or set(which) - set("ABCD"):
            raise SettingsError(f"`which` must name matrices among 'ABCD', "
                                f"got {which!r}; e.g. which='A'")
        t = float(t)
        ts = self.times
        if not ts[0] - 1e-12 <= t <= ts[-1] + 1e-12:
            raise SettingsError(f"t = {t} is outside the linearised times "
                                f"[{ts[0]}, {ts[-1]}]")
        if len(ts) == 1:
            return tuple(getattr(self, m)[0] for m in which)
        k = int(np.clip(np.searchsorted(ts, t, side="right") - 1, 0,
                        len(ts) - 2))
        dt = t - ts[k]
        return tuple(getattr(self, m)[k] + dt * self._slope(m)[k]
                     for m in which)

    def _slope(self, m):
        """The slopes of matrix `m` on each interval ``[t_k, t_k+1]``,
        shape (K - 1, ...) (kept)."""
        if m not in self._slopes:
            M = getattr(self, m)
            self._slopes[m] = np.diff(M, axis=0) / np.diff(self.times)[
                (slice(None),) + (None,) * (M.ndim - 1)]
        return self._slopes[m]

    def simulate(self, dx0: npt.ArrayLike,
                 du: Callable[[float], npt.ArrayLike] | None = None,
                 timepts: npt.ArrayLike | None = None, rtol: float = 1e-9,
                 atol: float = 1e-12) -> ct.TimeResponseData:
        """Propagate a perturbation through the linear time-varying model
        ``d(dx)/dt = A(t) dx + B(t) du(t)``, ``dy = C(t) dx + D(t) du``,
        with A..D linear in t between the t_k.

        Parameters
        ----------
        dx0 : array (n,)
        du : callable or None
            ``du(t) -> (p,)``; zero by default.
        timepts : array, optional
            Output times within the linearised span (default: `times`).
        rtol, atol : float
            Of the integration (scipy's DOP853).

        Returns
        -------
        control.TimeResponseData
            States dx and outputs dy at `timepts`, named as the system.
        """
        if len(self) < 2:
            raise SettingsError("a linear time-varying model needs at least "
                                "two linearisation times")
        if self.system.dt not in (0, None):
            raise SettingsError("`simulate` integrates a continuous-time "
                                "model; this linearisation is discrete: "
                                "iterate dx[k+1] = A[k] dx[k] + B[k] du[k]")
        n, p = self.A.shape[1], self.B.shape[2]
        dx0 = np.asarray(dx0, float).reshape(n)
        timepts = self.times if timepts is None else np.asarray(timepts)
        zero = np.zeros(p)

        def u(t):
            return zero if du is None else np.asarray(du(t), float).reshape(p)

        def rhs(t, x):
            A, B, _, _ = self.matrices_at(t)
            return A @ x + B @ u(t)

        sol = solve_ivp(rhs, (timepts[0], timepts[-1]), dx0, t_eval=timepts,
                        method="DOP853", rtol=rtol, atol=atol)
        if not sol.success:
            raise SimulationError(f"linear time-varying simulation failed: "
                                  f"{sol.message}")
        Y = np.empty((self.C.shape[1], len(timepts)))
        U = np.empty((p, len(timepts)))
        for k, t in enumerate(timepts):
            _, _, C, D = self.matrices_at(t)
            U[:, k] = u(t)
            Y[:, k] = C @ sol.y[:, k] + D @ U[:, k]
        return ct.TimeResponseData(
            timepts, Y, sol.y, U, issiso=False,
            output_labels=self.output_labels, input_labels=self.input_labels,
            state_labels=self.state_labels, sysname=self.system.name,
            title=f"Linear time-varying response of {self.system.name}")


@blas_threads(1)        # small dense matrices at each point: one BLAS thread
def linearize_along(sys: ClosedLoop | ct.InputOutputSystem | str |
                    FusedLoop | FusedSystem,
                    response: SimulationResult | ct.TimeResponseData,
                    timepts: npt.ArrayLike | None = None,
                    method: str = "auto",
                    params: Mapping[str, npt.ArrayLike] | None = None
                    ) -> Linearization:
    """Linearise `sys` at the times `timepts` of a simulated `response`.

    Parameters
    ----------
    sys : ClosedLoop, InterconnectedSystem, block, str or FusedLoop
        The closed loop, one of its blocks (the system or its name, e.g.
        ``"A1_ndo1"``), or an interconnect of its blocks
        (`ClosedLoop.agent_subsystem`); or a `FusedLoop` (or
        ``result.loop`` of a fused run): the whole loop by its generated
        Jacobian (module docstring; a block of a fused run is refused).
    response : SimulationResult or control.TimeResponseData
        A run of the closed loop (`masndo.simulate`, `FusedLoop.simulate`)
        for the loop and its blocks, or a standalone system's own
        response.
    timepts : array, optional
        The times t_k (each within the response; its output times by
        default).  The state and inputs are interpolated linearly between
        output times.
    method : {'auto', 'central-difference'}
        As `masndo.blocks.jacobian.block_jacobian` (a `FusedLoop`:
        ``'auto'`` only, its Jacobian is exact).
    params : dict, optional
        python-control parameters (``C1``, ``A1_C1``, `ClosedLoop.params`)
        to linearise at; by default those the `response` was run with
        (`SimulationResult.params`; the loop's defaults for a run without
        them).  The loop's blocks keep them afterwards, as after a run.

    Returns
    -------
    Linearization
        The linearisations at the times t_k, with the operating points.

    Raises
    ------
    SettingsError
        If a time of `timepts` is outside the response (or there is
        none), `method` is not one of the methods, a block given by name
        has no closed-loop response, `sys` is not part of the response's
        loop, the system is discrete (a sampled loop), a block of a fused
        run is given, the dense matrices of a fused loop would be too
        large, or a name of `params` is not a parameter of the system.
    UnknownNameError
        If no block of the loop has the name `sys`.
    DimensionError
        If a standalone system's response does not have its states and
        inputs, or a fused loop's response is not a run of its network.

    Notes
    -----
    A switching network's blocks are linearised at each t_k with the
    graph active at t_k (`masndo.loop.schedule.Schedule.index_at`; at a
    switch instant, the new graph), as the run evaluated them.

    Examples
    --------
    >>> import masndo
    >>> from masndo.analysis.linearize import linearize_along
    >>> res = masndo.simulate(masndo.load_scenario("paper").network,
    ...                       horizon=0.1, t_after=0.05)
    >>> lin = linearize_along(res.loop, res, timepts=[0.0, 0.1])
    >>> lin.A.shape, lin.B.shape, lin.methods["A1_plant"]
    ((2, 40, 40), (2, 40, 16), 'exact')
    >>> ndo = linearize_along("A1_ndo1", res, timepts=[0.0, 0.1])
    >>> ndo.system.name, ndo.A.shape
    ('A1_ndo1', (2, 2, 2))

    A fused run is linearised by the fused loop's exact Jacobian, with
    the interconnect's names and order:

    >>> from masndo.fast.fused import FusedLoop
    >>> fused = FusedLoop(masndo.load_scenario("paper").network)
    >>> run = fused.simulate(horizon=0.1, t_after=0.05)
    >>> lf = linearize_along(run.loop, run, timepts=[0.0, 0.1])
    >>> lf.methods, lf.state_labels == lin.state_labels
    ({'closed_loop': 'exact'}, True)
    """
    fused = _fused_of(sys, response)
    if fused is not None:
        return _linearize_fused(fused, response, timepts, method, params)
    # the block path: `sys` is a loop, a system, a block or its name, and
    # `top` the response's loop or None, told apart below at run time
    sys = cast(Any, sys)
    loop, data = _loop_and_data(response)
    if params is None and loop is not None:
        params = getattr(response, "params", None) or {}
    top: Any = loop.system if loop is not None else None
    if hasattr(sys, "system") and hasattr(sys, "blocks"):     # ClosedLoop
        sys = sys.system
    if isinstance(sys, str):
        if top is None:
            raise SettingsError(f"block {sys!r} given by name needs a "
                                f"closed-loop response (masndo.simulate)")
        found = [s for s in top.syslist if s.name == sys]
        if not found:
            raise UnknownNameError(f"no block {sys!r} in the loop; its "
                                   f"blocks are "
                                   f"{[s.name for s in top.syslist]}")
        sys = found[0]
    if ct.isdtime(sys, strict=True) or (top is not None and
                                        ct.isdtime(top, strict=True)):
        raise SettingsError(
            "linearize_along linearises continuous-time systems; this one is"
            " discrete (a sampled loop or a Co-Simulation block).  Linearise "
            "the continuous loop (network.closed_loop()) instead")
    t_all = np.asarray(data.time, float)
    timepts = _times(t_all, timepts)
    X = _interp(t_all, np.asarray(data.states), timepts)
    U = _interp(t_all, np.asarray(data.inputs).reshape(-1, len(t_all)),
                timepts)
    whole = top is not None and sys is top
    block = part = None
    if top is not None and not whole and \
            isinstance(sys, ct.InterconnectedSystem):
        part = _part_map(top, sys)              # e.g. one agent's subsystem
    elif top is not None and not whole:
        ks = [k for k, s in enumerate(top.syslist) if s is sys or
              s.name == sys.name]
        if not ks:
            raise SettingsError(f"{sys.name!r} is not a block of the "
                                f"response's loop; give the loop's own "
                                f"block (loop.blocks[agent][block]) or its "
                                f"name")
        block = ks[0]
        sys = top.syslist[block]
    if top is None and (X.shape[0] != sys.nstates or
                        U.shape[0] != sys.ninputs):
        raise DimensionError(f"the response has {X.shape[0]} states and "
                             f"{U.shape[0]} inputs, {sys.name!r} has "
                             f"{sys.nstates} and {sys.ninputs}; give the "
                             f"response of this system "
                             f"(control.input_output_response)")
    if params is not None:
        owner = top if top is not None else sys
        check_names(owner.params, params, f"system {owner.name!r}")
        _ct.update_params(owner, params)
        if top is not None and not whole and sys is not top:
            _ct.update_params(sys, params)
    fast = _one_pass(top) if top is not None else None
    sub_fast = _one_pass(sys) if part is not None else None
    mats, ops, methods = [], [], {}
    modal = _modal_blocks(top if top is not None else sys)
    saved = [b.modes.copy() for b, _ in modal]
    for k, t in enumerate(timepts):
        for b, xs in modal:      # the modes of the response's state at t_k
            b.set_modes_from(X[xs, k])
        if top is not None:
            ulist, ylist = fast.signals(t, X[:, k], U[:, k]) if fast else \
                _ct.static_io(top, t, X[:, k], U[:, k])
        if whole:
            A, B, C, D, how = _assemble(top, t, X[:, k], ulist, method)
            x, u = X[:, k], U[:, k]
            y = np.asarray(top.output_map) @ ylist
        elif part is not None:
            states, from_u, from_w = part
            x = X[states, k]
            u = np.where(from_w >= 0, U[np.maximum(from_w, 0), k],
                         ulist[np.maximum(from_u, 0)])
            fsub = sub_fast if sub_fast is not None else None
            ul = fsub.signals(t, x, u)[0] if fsub else \
                _ct.static_io(sys, t, x, u)[0]
            A, B, C, D, how = _assemble(sys, t, x, ul, method)
            y = np.asarray(sys.output(t, x, u)).reshape(-1)
        elif block is not None:
            xs = slice(top.state_offset[block],
                       top.state_offset[block] + sys.nstates)
            us = slice(top.input_offset[block],
                       top.input_offset[block] + sys.ninputs)
            x, u = X[xs, k], ulist[us]
            A, B, C, D, how = _jacobian(sys, t, x, u, method)
            ys = slice(top.output_offset[block],
                       top.output_offset[block] + sys.noutputs)
            y = ylist[ys]
        else:
            x, u = X[:, k], U[:, k]
            A, B, C, D, how = _jacobian(sys, t, x, u, method)
            y = np.asarray(sys.output(t, x, u)).reshape(-1)
        methods.update(how)
        mats.append((A, B, C, D))
        ops.append((x, u, y))
    for (b, _), modes in zip(modal, saved):
        b.modes = modes
    A, B, C, D = (np.array([m[i] for m in mats]) for i in range(4))
    x_op, u_op, y_op = (np.array([o[i] for o in ops]) for i in range(3))
    return Linearization(sys, timepts, A, B, C, D, x_op, u_op, y_op,
                         methods)


def _times(t_all: npt.NDArray[np.float64], timepts: npt.ArrayLike | None
           ) -> npt.NDArray[np.float64]:
    """The linearisation times (`timepts`, the response's `t_all` by
    default), checked within the response."""
    timepts = t_all if timepts is None else np.atleast_1d(
        np.asarray(timepts, float))
    if timepts.size == 0:
        raise SettingsError("`timepts` is empty; give at least one time")
    outside = timepts[(timepts < t_all[0] - 1e-12) |
                      (timepts > t_all[-1] + 1e-12)]
    if outside.size:
        raise SettingsError(f"`timepts`: t = {outside[0]:g} is outside the "
                            f"response [{t_all[0]:g}, {t_all[-1]:g}]; give "
                            f"times within the run, or simulate longer")
    return timepts


# -- the fused loop -----------------------------------------------------------

#: the most bytes the dense matrices of a fused linearisation may take;
#: beyond, `linearize_along` refuses and points to the sparse Jacobians
DENSE_BYTES = 2 * 1024 ** 3


class FusedSystem:
    """What a `Linearization` of a fused loop knows of its system: the
    interconnect's names (``closed_loop``, its state, input and output
    labels in its order), continuous time."""

    name = "closed_loop"
    dt = 0

    def __init__(self, fused: FusedLoop, jac: FusedJacobian) -> None:
        self.fused = fused
        self.state_labels = list(jac.state_labels)
        self.input_labels = list(jac.input_labels)
        self.output_labels = list(jac.output_labels)
        self.nstates, self.ninputs = len(self.state_labels), len(
            self.input_labels)
        self.noutputs = len(self.output_labels)


def _is_fused(obj):
    from masndo.fast.fused import FusedLoop
    return isinstance(obj, FusedLoop)


def _fused_of(sys, response):
    """The `FusedLoop` to linearise: `sys` itself, or the loop of a
    fused run given as `sys`; None for the block path.  Anything else
    with a fused run is refused (the fused path has no blocks)."""
    if _is_fused(sys):
        return sys
    loop = getattr(response, "loop", None)
    if not _is_fused(loop):
        return None
    if sys is loop or isinstance(sys, FusedSystem):
        return loop
    raise SettingsError(
        f"this result comes from the fused path, which linearises the "
        f"whole loop by its generated Jacobian: linearize_along(result."
        f"loop, result); for {getattr(sys, 'name', sys)!r} (a block, a "
        f"part of the loop or its interconnect) simulate the interconnect "
        f"(engine='interconnect', network.closed_loop()) and linearise "
        f"that")


def _same_params(a, b):
    a, b = dict(a or {}), dict(b or {})
    return a.keys() == b.keys() and all(
        np.array_equal(np.asarray(a[k], float), np.asarray(b[k], float))
        for k in a)


def _linearize_fused(fused, response, timepts, method, params):
    """`linearize_along` of a `FusedLoop` (its exact generated Jacobians,
    `masndo.fast.compiled.jacobian`) along `response`, whose states are
    found by their labels (a fused or an interconnect run of the same
    network); the result is named and ordered as the interconnect's."""
    from masndo.fast.compiled.jacobian import fused_jacobian
    if method not in ("auto", "exact"):
        raise SettingsError(
            f"`method` = {method!r}: the fused loop's Jacobian is exact "
            f"(generated from its definition); use method='auto', or "
            f"linearise the interconnect for {method!r} block Jacobians")
    data = response.response if hasattr(response, "response") and \
        hasattr(response, "loop") else response
    if params is None:
        params = getattr(response, "params", None) or {}
    if not _same_params(params, fused._params):
        from masndo.fast.fused import FusedLoop      # checks the names
        fused = FusedLoop(fused.network, fused.backend, params)
    jac = fused_jacobian(fused)
    t_all = np.asarray(data.time, float)
    timepts = _times(t_all, timepts)
    labels = list(getattr(data, "state_labels", None) or [])
    where = {lab: k for k, lab in enumerate(labels)}
    missing = [lab for lab in fused.state_labels if lab not in where]
    if missing or len(labels) != fused.nstates:
        raise DimensionError(
            f"the response's {len(labels)} states are not the {fused.nstates}"
            f" states of this loop (missing {missing[:3]}"
            f"{' ...' if len(missing) > 3 else ''}); give a run of this "
            f"network (masndo.simulate, FusedLoop.simulate)")
    states = np.asarray(data.states).reshape(len(labels), len(t_all))
    X = _interp(t_all, states[[where[lab] for lab in fused.state_labels]],
                timepts)
    in_labels = list(getattr(data, "input_labels", None) or [])
    inputs = np.asarray(data.inputs).reshape(-1, len(t_all))
    extra = [lab for lab in in_labels if lab not in jac.input_labels]
    if extra:
        raise DimensionError(
            f"the response has inputs {extra[:3]} that the loop does not "
            f"have (its inputs are {jac.input_labels[:2]} ...)")
    U = np.zeros((len(jac.input_labels), timepts.size))
    if in_labels:
        rows = [jac.input_labels.index(lab) for lab in in_labels]
        U[rows] = _interp(t_all, inputs, timepts)
    n, nu, ny = jac.nx, jac.nu, jac.ny
    need = 8 * timepts.size * (n + ny) * (n + nu)
    if need > DENSE_BYTES:
        raise SettingsError(
            f"the {timepts.size} dense linearisations of this "
            f"{n}-state loop would take {need / 1e9:.1f} GB; give fewer "
            f"`timepts`, or take the sparse Jacobians point by point: "
            f"FusedLoop.jacobian(t, X, sparse=True)")
    graph = None if fused.schedule is None else np.array(
        [fused.schedule.index_at(t) for t in timepts])
    A, B, C, D, Y = jac.matrices(timepts, X.T, U.T, order="interconnect",
                                 sparse=False, graph=graph)
    system = FusedSystem(fused, jac)
    return Linearization(system, timepts, A, B, C, D,
                         X[jac.permutation].T, U.T, Y,
                         {system.name: "exact"})


def _modal_blocks(system):
    """The blocks of `system` whose discrete state follows from their
    continuous state (native plants of models with events: ``modes =
    sign(z(x))``), as ``(block, state slice)``; other event sources that
    switch (`masndo.events.switches`: an FMU's internal variables) are
    refused, as the response does not hold their discrete state at the
    times t_k.  A source that does not switch (an FMU that only asks for
    completed integrator steps) is continuous and linearised as any
    block."""
    from masndo.events import event_sources, switches
    found, other = [], []
    for k, b in event_sources(system):
        if not switches(b):
            continue
        if not callable(getattr(b, "set_modes_from", None)):
            other.append(b.name)
            continue
        off = 0 if k is None else system.state_offset[k]
        found.append((b, slice(off, off + b.nstates)))
    if other:
        raise SettingsError(
            f"linearize_along: block(s) {other} are event sources whose "
            f"discrete state at the times t_k is not in the response; "
            f"linearise them at the current state with linearize_at, or "
            f"replace them by their native plant")
    return found


def _part_map(top, sub):
    """For an interconnect `sub` of some of `top`'s blocks: the indices of
    its states in top's state vector, and for each of its inputs where its
    value comes from: a loop input of top of the same name (``from_w``),
    else the internal input of top that the sub-input drives, which must
    then have one source of gain 1 in top (``from_u``); -1 where unused."""
    index = {s.name: k for k, s in enumerate(top.syslist)}
    missing = [s.name for s in sub.syslist if s.name not in index]
    if missing:
        raise SettingsError(f"{sub.name!r} holds block(s) {missing} that "
                            f"are not in the response's loop; build it from "
                            f"the loop's blocks (ClosedLoop.agent_subsystem)")
    states, top_in = [], []
    for s in sub.syslist:
        k = index[s.name]
        states += range(top.state_offset[k], top.state_offset[k] + s.nstates)
        top_in += range(top.input_offset[k], top.input_offset[k] + s.ninputs)
    imap = np.asarray(sub.input_map)
    cmap, tmap = np.asarray(top.connect_map), np.asarray(top.input_map)
    top_inputs = list(top.input_labels)
    from_u = np.full(sub.ninputs, -1)
    from_w = np.full(sub.ninputs, -1)
    for j, lab in enumerate(sub.input_labels):
        if lab in top_inputs:
            from_w[j] = top_inputs.index(lab)
            continue
        rows = np.flatnonzero(imap[:, j])
        if rows.size == 0:
            raise SettingsError(f"input {lab!r} of {sub.name!r} drives no "
                                f"block; remove it from the subsystem")
        r = top_in[rows[0]]
        gains = np.concatenate([cmap[r][cmap[r] != 0], tmap[r][tmap[r] != 0]])
        if gains.size != 1 or gains[0] != 1.0:
            raise SettingsError(f"input {lab!r} of {sub.name!r} feeds a "
                                f"block input that the loop drives from "
                                f"{gains.size} source(s) (gains "
                                f"{gains.tolist()}); give the subsystem that "
                                f"input under the loop's name")
        from_u[j] = r
    return np.array(states, dtype=int), from_u, from_w


def _loop_and_data(response):
    if hasattr(response, "response") and hasattr(response, "loop"):
        if not hasattr(response.loop, "system"):
            raise SettingsError(
                "this result comes from the fused path, which has no blocks "
                "to linearise; simulate the interconnect (engine="
                "'interconnect', network.closed_loop()) and linearise that")
        return response.loop, response.response        # SimulationResult
    return None, response


def _interp(t_all, values, timepts):
    values = np.atleast_2d(values)
    if values.shape[0] == 0:
        return np.zeros((0, len(timepts)))
    return np.array([np.interp(timepts, t_all, row) for row in values])
