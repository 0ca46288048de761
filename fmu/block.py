"""Any FMI 2.0 Model Exchange FMU as a continuous python-control block.

`FMUPlant` is a `control.NonlinearIOSystem` whose states are the FMU's
continuous states (named after the state variables its ``Derivatives`` list
points to, in that order), whose inputs and outputs are its Real variables of
causality ``input`` and ``output`` (in the order of ``ModelVariables``, with
their names).  The update function sets time, states and inputs and returns
the derivatives, the output function returns the outputs; both are pure in
``(t, x, u)``, so python-control and scipy may call them at trial points in
any order.

The block sits on fmpy's wrapper (`fmpy.fmi2.FMU2Model`, its one-to-one
``fmi2*`` layer with value-reference arrays built once); it owns one FMU
instance and one unzip folder, released by `FMUPlant.close` or the context
manager (terminate, free the instance, remove the folder).  A
`weakref.finalize` safety net releases them if a block is garbage-collected
unclosed; nothing relies on ``__del__``.

Purity and speed: the instance remembers the last ``(t, x, u)`` it was given
and the derivatives and outputs computed there.  A call compares its
arguments with them exactly (``t`` by value, ``x`` and ``u`` by their bytes),
sets only what differs and reuses what is still valid.  python-control
evaluates each block's outputs several times per right-hand side (its
static-I/O loop), the last time with the arguments of the right-hand side
call that follows, so most calls cost one comparison.

Errors: an FMI call that returns ``fmi2Error`` or ``fmi2Fatal`` raises
`FMICallError` naming the function, the status, the time and the FMU's log
messages; the instance is freed first and the folder removed (after
``fmi2Fatal`` the instance is not freed, as FMI 2.0 forbids any further call,
but the library is unloaded and the folder removed).  ``fmi2Discard`` raises
`FMICallError` too but keeps the instance, which FMI 2.0 leaves usable.

Log messages: an FMU's logger is variadic, so fmpy formats its messages in a
small C proxy (``fmpy.logging.addLoggerProxy``) that forwards them to one
process-wide Python function.  Every block installs the same router, which
files each message under its instance (by ``componentEnvironment``) and
prints the messages of other fmpy instances as fmpy does.  Code that later
installs its own fmpy logger (``fmpy.simulate_fmu(logger=...)``) takes the
proxy over until the next block is created.
"""

import weakref
from pathlib import Path
from ctypes import c_double

import numpy as np
import control as ct
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (
    FMU2Model, fmi2ValueReference, fmi2Real,
    fmi2Error, fmi2Fatal)

from masndo import control_adapter
from masndo.errors import FMUError, FMICallError
from masndo.fmu.archive import check_fmu, extract_fmu
from masndo.fmu._support import (
    STATUS_NAMES, FMUBlockLifecycle, FMUInstance, _apply_start_values,
    _start_value_plan, _vector, status_name)

__all__ = ["FMUPlant", "STATUS_NAMES"]

_FLOAT = np.dtype(float)
_EVENT_ITERATIONS = 100    # event iterations allowed at initialization


@control_adapter.evaluates_itself("_update", "_output")
class FMUPlant(FMUBlockLifecycle, ct.NonlinearIOSystem):
    """An FMI 2.0 Model Exchange FMU as a continuous `NonlinearIOSystem`.

    Parameters
    ----------
    path : str or os.PathLike
        The ``.fmu`` file.  It is checked before anything is extracted or
        loaded (`masndo.fmu.archive.check_fmu`); a file that cannot be used
        raises `FMUError` naming the problem and the fix.
    name : str, optional
        The system's name (python-control's generic ``sys[k]`` if omitted).
    start_values : dict, optional
        ``{variable name: value}`` set before initialization: parameters,
        and start values of states or inputs (as in
        ``fmpy.simulate_fmu(start_values=...)``).
    start_time : float, optional
        The time the instance is initialized at (default 0).
    tempdir : str or os.PathLike, optional
        The parent folder of the block's unzip folder (``masndo-fmu-*``;
        the system's temporary directory by default).
    debug_logging : bool, optional
        Instantiate with ``loggingOn`` (the FMU's debug messages are then
        collected in `log` too).

    Attributes
    ----------
    path : pathlib.Path
    model_description : fmpy.model_description.ModelDescription
    state_vrs, input_vrs, output_vrs, derivative_vrs : tuple of int
        Value references, in the order of states, inputs, outputs.

    Notes
    -----
    Callbacks follow python-control: ``updfcn(t, x, u, params) -> dx`` and
    ``outfcn(t, x, u, params) -> y`` with `x` of shape (nstates,), `u` of
    shape (ninputs,), ``dx`` of shape (nstates,) and ``y`` of shape
    (noutputs,); `params` is ignored (set FMU parameters with
    `start_values`).  Both return new arrays.

    Events are not handled: the FMU is initialized, its event iteration run,
    then it stays in continuous-time mode (``fmi2CompletedIntegratorStep``
    is not called, as python-control has no notion of accepted steps).  Use
    FMUs whose equations are continuous.

    `copy` (which python-control's `interconnect` and masndo's
    ``Network.closed_loop(replace=...)`` call) opens an independent block of
    the same file: its own instance and folder, the same start values and
    initial state, which its owner closes.

    `close` releases the instance and the folder; calling it again raises
    `FMUError`.  After an FMI error has released the block, `close` does
    nothing (so a ``finally: block.close()`` does not hide the error), and
    leaving a ``with`` block never raises for a block already released.

    Examples
    --------
    >>> with FMUPlant("oscillator.fmu", name="osc") as osc:   # doctest: +SKIP
    ...     resp = ct.input_output_response(osc, T, U, osc.initial_state())
    """

    def __init__(self, path, name=None, *, start_values=None, start_time=0.0,
                 tempdir=None, debug_logging=False):
        md = check_fmu(path, "ModelExchange")
        start = _start_value_plan(md, start_values or {}, path)
        self.path = Path(path)
        self.model_description = md
        self._options = dict(start_values=dict(start_values or {}),
                             start_time=float(start_time), tempdir=tempdir,
                             debug_logging=bool(debug_logging))

        variables = md.modelVariables
        states = [u.variable.derivative for u in md.derivatives]
        inputs = [v for v in variables
                  if v.causality == "input" and v.type == "Real"]
        outputs = [v for v in variables
                   if v.causality == "output" and v.type == "Real"]
        self.state_vrs = tuple(v.valueReference for v in states)
        self.derivative_vrs = tuple(u.variable.valueReference
                                    for u in md.derivatives)
        self.input_vrs = tuple(v.valueReference for v in inputs)
        self.output_vrs = tuple(v.valueReference for v in outputs)

        super().__init__(self._updfcn, self._outfcn, name=name,
                         states=[v.name for v in states],
                         inputs=[v.name for v in inputs],
                         outputs=[v.name for v in outputs], dt=0)
        self.direct_feedthrough = _feedthrough(md, inputs)

        self._buffers()
        folder = extract_fmu(self.path, tempdir)
        self._inst = _Instance(folder, self._options["debug_logging"])
        self._finalizer = weakref.finalize(self, self._inst.release)
        try:
            self._inst.load(md, self.name or md.modelName, self.path)
            self._initialize(start, float(start_time))
        except FMICallException as exc:
            self._fail(exc, float(start_time), release=True)
        except BaseException:
            self._finalizer()
            raise
        self._bind()

    # -- python-control interface ------------------------------------------

    def _update(self, t, x, u):
        """dx/dt at ``(t, x, u)`` (float arrays), from the cache if valid."""
        if x.dtype != _FLOAT or u.dtype != _FLOAT:   # keys compare bytes
            x, u = x.astype(float), u.astype(float)
        if self._dx_ok and t == self._t and x.tobytes() == self._xb \
                and u.tobytes() == self._ub:
            return self._dx.copy()
        self._load(t, x, u)
        if not self._dx_ok:
            if self._nx:
                try:
                    self._get_derivatives(self._c, self._dx_buf, self._nx)
                except FMICallException as exc:
                    self._fail(exc, t)
            self._dx_ok = True
        return self._dx.copy()

    def _output(self, t, x, u):
        """y at ``(t, x, u)`` (float arrays), from the cache if valid."""
        if x.dtype != _FLOAT or u.dtype != _FLOAT:   # keys compare bytes
            x, u = x.astype(float), u.astype(float)
        if self._y_ok and t == self._t and x.tobytes() == self._xb \
                and u.tobytes() == self._ub:
            return self._y.copy()
        self._load(t, x, u)
        if not self._y_ok:
            if self._ny:
                try:
                    self._get_real(self._c, self._vr_y, self._ny, self._y_buf)
                except FMICallException as exc:
                    self._fail(exc, t)
            self._y_ok = True
        return self._y.copy()

    def _updfcn(self, t, x, u, params=None):
        """``updfcn(t, x, u, params) -> dx/dt``, shape (nstates,)."""
        return self._update(t, _vector(x), _vector(u))

    def _outfcn(self, t, x, u, params=None):
        """``outfcn(t, x, u, params) -> y``, shape (noutputs,)."""
        return self._output(t, _vector(x), _vector(u))

    def dynamics(self, t, x, u, params=None):
        """The derivatives dx/dt at ``(t, x, u)``, shape (nstates,)."""
        return self._updfcn(t, x, u)

    def output(self, t, x, u, params=None):
        """The outputs y at ``(t, x, u)``, shape (noutputs,)."""
        return self._outfcn(t, x, u)

    # -- initial state -----------------------------------------------------

    def initial_state(self, values=None):
        """The default initial state, shape (nstates,).

        It is the FMU's continuous states after initialization (its start
        values, or `start_values`), unless changed by `set_initial_state`.

        Parameters
        ----------
        values : dict, optional
            ``{state name: value}`` overriding some entries (the block's
            default is not changed).
        """
        x0 = self._x0.copy()
        if values:
            for i, v in self._state_items(values, "initial_state"):
                x0[i] = v
        return x0

    def set_initial_state(self, values):
        """Set entries of the default initial state from
        ``{state name: value}``."""
        for i, v in self._state_items(values, "set_initial_state"):
            self._x0[i] = v

    # -- exact Jacobians ---------------------------------------------------

    @property
    def provides_directional_derivative(self):
        """Whether the FMU declares ``providesDirectionalDerivative``."""
        return bool(self.model_description.modelExchange
                    .providesDirectionalDerivative)

    def jacobians(self, t, x, u):
        """Exact Jacobians from ``fmi2GetDirectionalDerivative``.

        Returns
        -------
        (A, B, C, D) or None
            ``A = df/dx`` (nstates, nstates), ``B = df/du`` (nstates,
            ninputs), ``C = dh/dx`` (noutputs, nstates), ``D = dh/du``
            (noutputs, ninputs) at ``(t, x, u)``; None if the FMU does not
            provide directional derivatives.
        """
        if not self.provides_directional_derivative:
            return None
        x, u = _vector(x), _vector(u)
        self._load(t, x, u)
        nx, nu, ny = self._nx, self._nu, self._ny
        knowns = self.state_vrs + self.input_vrs
        n_unknown = nx + ny
        unknown = (fmi2ValueReference * n_unknown)(*(self.derivative_vrs
                                                     + self.output_vrs))
        known = (fmi2ValueReference * 1)()
        seed = (fmi2Real * 1)(1.0)
        column = (fmi2Real * n_unknown)()
        J = np.zeros((n_unknown, nx + nu))
        for j, vr in enumerate(knowns):
            known[0] = vr
            if n_unknown:
                try:
                    self._fmu.fmi2GetDirectionalDerivative(
                        self._c, unknown, n_unknown, known, 1, seed, column)
                except FMICallException as exc:
                    self._fail(exc, t)
                J[:, j] = column
        return J[:nx, :nx], J[:nx, nx:], J[nx:, :nx], J[nx:, nx:]

    # -- lifecycle (closing: FMUBlockLifecycle) ----------------------------

    @property
    def _failed(self):
        return self._inst.error is not None

    @property
    def _reopen(self):
        return f"FMUPlant({str(self.path)!r})"

    @property
    def _time_now(self):
        return self._t

    def copy(self, name=None, use_prefix_suffix=True):
        """An independent block of the same FMU (own instance and folder).

        Same start values and default initial state; the copy is closed on
        its own.  Naming as `InputOutputSystem.copy`.
        """
        self._check_open("copy")
        name = control_adapter.copy_name(self, name, use_prefix_suffix)
        new = FMUPlant(self.path, name, **self._options)
        new._x0[:] = self._x0
        return new

    def __repr__(self):
        state = "closed" if self.closed else "open"
        return (f"<FMUPlant {self.name!r} of {self.path.name}: "
                f"{self.nstates} states, {self.ninputs} inputs, "
                f"{self.noutputs} outputs, {state}>")

    # -- private -----------------------------------------------------------

    def _buffers(self):
        """ctypes buffers and their numpy views, built once."""
        self._nx, self._nu, self._ny = (len(self.state_vrs),
                                        len(self.input_vrs),
                                        len(self.output_vrs))
        self._vr_u = (fmi2ValueReference * self._nu)(*self.input_vrs)
        self._vr_y = (fmi2ValueReference * self._ny)(*self.output_vrs)
        self._x_buf = (c_double * self._nx)()
        self._u_buf = (c_double * self._nu)()
        self._dx_buf = (c_double * self._nx)()
        self._y_buf = (c_double * self._ny)()
        self._xv = np.ctypeslib.as_array(self._x_buf) if self._nx \
            else np.zeros(0)
        self._uv = np.ctypeslib.as_array(self._u_buf) if self._nu \
            else np.zeros(0)
        self._dx = np.ctypeslib.as_array(self._dx_buf) if self._nx \
            else np.zeros(0)
        self._y = np.ctypeslib.as_array(self._y_buf) if self._ny \
            else np.zeros(0)
        self._forget()

    def _forget(self):
        """Forget what the instance holds: the next call sets everything."""
        self._t = None
        self._xb = self._ub = None
        self._dx_ok = self._y_ok = False

    def _bind(self):
        fmu = self._fmu = self._inst.fmu
        self._c = fmu.component
        self._set_time = fmu.fmi2SetTime
        self._set_states = fmu.fmi2SetContinuousStates
        self._set_real = fmu.fmi2SetReal
        self._get_real = fmu.fmi2GetReal
        self._get_derivatives = fmu.fmi2GetDerivatives

    def _unbind(self):
        self._forget()
        self._fmu = self._c = None
        self._set_time = self._set_states = self._set_real = None
        self._get_real = self._get_derivatives = None

    def _check_open(self, what):
        if self._inst.fmu is not None:
            return
        if self._inst.error is not None:
            e = self._inst.error
            when = f" at t = {e.time:.6g} s" if e.time is not None else ""
            raise FMUError(f"FMU block '{self.name}' ({self.path.name}) was "
                           f"released after {e.function} returned "
                           f"{e.status}{when}; cannot {what}. Open a new "
                           f"FMUPlant({str(self.path)!r}).")
        raise FMUError(f"FMU block '{self.name}' ({self.path.name}) is "
                       f"closed; cannot {what}. Open a new "
                       f"FMUPlant({str(self.path)!r}).")

    def _load(self, t, x, u):
        """Make the instance hold ``(t, x, u)``, setting only what differs."""
        if self._inst.fmu is None:
            self._check_open("evaluate")
        try:
            if t != self._t:
                self._t = None
                self._dx_ok = self._y_ok = False
                self._set_time(self._c, t)
                self._t = t
            xb = x.tobytes()
            if xb != self._xb:
                self._xb = None
                self._dx_ok = self._y_ok = False
                if self._nx:
                    self._xv[:] = x
                    self._set_states(self._c, self._x_buf, self._nx)
                self._xb = xb
            ub = u.tobytes()
            if ub != self._ub:
                self._ub = None
                self._dx_ok = self._y_ok = False
                if self._nu:
                    self._uv[:] = u
                    self._set_real(self._c, self._vr_u, self._nu, self._u_buf)
                self._ub = ub
        except FMICallException as exc:
            self._fail(exc, t)

    def _initialize(self, start, t0):
        fmu = self._inst.fmu
        fmu.setupExperiment(startTime=t0)
        _apply_start_values(fmu, start)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        for _ in range(_EVENT_ITERATIONS):
            needed, terminate = fmu.newDiscreteStates()[:2]
            if terminate:
                raise FMUError(f"FMU file '{self.path}': the FMU asked to "
                               f"terminate during initialization. Check its "
                               f"start values and parameters.")
            if not needed:
                break
        else:
            raise FMUError(f"FMU file '{self.path}': the event iteration at "
                           f"initialization did not settle in "
                           f"{_EVENT_ITERATIONS} iterations.")
        fmu.enterContinuousTimeMode()
        x0 = (c_double * self._nx)()
        if self._nx:
            fmu.fmi2GetContinuousStates(fmu.component, x0, self._nx)
        self._x0 = np.array(x0[:], dtype=float)

    def _fail(self, exc, t, release=False):
        """Turn fmpy's FMICallException into FMICallError; release the
        instance first on fmi2Error or fmi2Fatal (or if `release`)."""
        status = status_name(exc.status)
        log = self.log
        self._forget()
        time = None if t is None else float(t)
        released = (release or exc.status in (fmi2Error, fmi2Fatal)
                    or not 0 <= exc.status < 6)
        when = f" at t = {time:.6g} s" if time is not None else ""
        fix = ("the instance was freed and its unzip folder removed: fix "
               "what the FMU's log reports (inputs, states or parameters "
               "out of its range) and open a new FMUPlant"
               if released else
               "the instance is still usable: FMI 2.0 lets an FMU decline "
               "a point, e.g. outside its domain")
        err = FMICallError(
            exc.function, status, time, log,
            message=f"FMU block '{self.name}' ({self.path.name}): "
                    f"{exc.function} returned {status}{when} ({fix})")
        if released:
            self._finalizer.detach()
            self._inst.release(after=exc.status)
            self._inst.error = err
            self._unbind()
        raise err from exc

    def _state_items(self, values, where):
        index = {n: i for i, n in enumerate(self.state_labels)}
        unknown = sorted(set(values) - set(index))
        if unknown:
            raise FMUError(f"`{where}`: {unknown} are not states of FMU "
                           f"block '{self.name}'; its states are "
                           f"{list(index)}.")
        items = []
        for k, v in values.items():
            v = float(v)
            if not np.isfinite(v):
                raise FMUError(f"`{where}`: the value of state {k!r} must "
                               f"be finite, not {v}.")
            items.append((index[k], v))
        return items


class _Instance(FMUInstance):
    """A Model Exchange instance; ``error`` is the FMICallError that
    released it, if any."""

    fmu_class = FMU2Model
    interface = "modelExchange"

    def __init__(self, folder, debug_logging=False):
        super().__init__(folder, debug_logging)
        self.error = None


def _feedthrough(md, inputs):
    """The input names the outputs depend on at the same instant, from the
    ModelStructure (every input if an output declares no dependencies)."""
    names = {v.name for v in inputs}
    found = set()
    for unknown in md.outputs:
        if unknown.dependencies is None:
            return tuple(sorted(names))
        found |= {v.name for v in unknown.dependencies} & names
    return tuple(sorted(found))
