"""Any FMI 2.0 Co-Simulation FMU as a discrete-time python-control block.

`FMUSlave` is a `control.NonlinearIOSystem` with ``dt = h`` whose inputs and
outputs are the FMU's Real variables of causality ``input`` and ``output``
(in the order of ``ModelVariables``, with their names).  Each sample is one
``fmi2DoStep(t_k, h)``: the inputs are set before it and held over the step
(zero-order hold), the outputs are read after it.

The state, and why
------------------
A Co-Simulation FMU hides its state, and it advances only forward, one
``fmi2DoStep`` at a time.  python-control's discrete-time simulation calls a
block's output function any number of times per sample (an interconnect
evaluates it in its static-I/O loop, and at the same ``(t, x, u)`` again and
again) and the update function once per sample, in order.  So the block's
python-control state is **the FMU's outputs at the current sample**:

- ``outfcn(t, x, u) = x``: pure, it never touches the FMU, so asking for the
  outputs any number of times cannot advance it;
- ``updfcn(t_k, x_k, u_k)`` sets the inputs ``u_k``, calls
  ``fmi2DoStep(t_k, t_{k+1} - t_k)`` and returns the outputs read after it,
  ``x_{k+1} = y(t_{k+1})``.

There is no direct feedthrough: an output that depends on an input (the
exported FMUs' ``Dq[l] = DeltaF^q(x) + d^q``) is read after the step, with
the input of the previous sample (as ``fmpy.simulate_fmu`` records it).  The
initial state `initial_state` is the outputs after initialization, with the
inputs' start values (set them with `start_values` to start from u(t0)).
The state cannot be set: the FMU's initial state is chosen with
`start_values`.

Sample times are ``t_k = start_time + k h`` (computed, not accumulated, and
the step sizes ``t_{k+1} - t_k`` as ``fmpy.simulate_fmu`` computes them).
The update checks that it is called in order: at the sample the FMU is at,
with the state it returned last (else `FMUError`).  Called again with the
arguments of the step just taken, it returns that step's result.

Reset
-----
An update at the initial time ``t_0`` when the FMU has moved on (a second
simulation, ``input_output_response`` run again) first puts the FMU back in
its initial state, so that every simulation from ``t_0`` gives the same
result:

- ``reset='state'``: restore the FMU state captured with
  ``fmi2GetFMUstate`` right after initialization (``fmi2SetFMUstate``);
  chosen by ``'auto'`` when the FMU declares ``canGetAndSetFMUstate``;
- ``reset='instantiate'``: ``fmi2Terminate``, ``fmi2FreeInstance``, then
  ``fmi2Instantiate`` and the same initialization again (the binary stays
  loaded); chosen by ``'auto'`` otherwise.

Any other time going backwards (or a sample skipped) raises `FMUError`.

Communication step
------------------
The block refuses, before anything is extracted, an FMU without
Co-Simulation (a Model Exchange FMU belongs in the continuous
`masndo.fmu.FMUPlant`), ``h <= 0``, and a step the FMU cannot take: an FMU
with ``canHandleVariableCommunicationStepSize="false"`` that reports its
fixed step (``DefaultExperiment stepSize``) accepts only multiples of it.

Lifecycle, errors and logging are those of `masndo.fmu.block.FMUPlant`, on
fmpy's wrapper `fmpy.fmi2.FMU2Slave`: one instance and one unzip folder per
block, released by `close` or the context manager, a `weakref.finalize`
safety net, `FMICallError` (function, status, time, the FMU's log) for an
FMI call that fails, after which the instance is freed and the folder
removed (``fmi2Discard`` keeps the instance: the next simulation from
``t_0`` resets it), and the same process-wide log router.
"""

import math
import weakref
from ctypes import c_double
from pathlib import Path

import numpy as np
import control as ct
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (
    FMU2Slave, fmi2ValueReference, fmi2Discard,
    fmi2Fatal, fmi2True, fmi2False)
from fmpy.model_description import read_model_description

from masndo import control_adapter
from masndo.errors import FMUError, FMICallError
from masndo.fmu.archive import check_fmu, extract_fmu
from masndo.fmu._support import (
    FMUBlockLifecycle, FMUInstance, _apply_start_values,
    _start_value_plan, _vector, status_name as _status_name)

__all__ = ["FMUSlave", "RESET_METHODS"]

#: Values of `FMUSlave`'s ``reset`` argument.
RESET_METHODS = ("auto", "state", "instantiate")

_MULTIPLE_RTOL = 1e-9   # h / fixed step must be an integer to within this
_TIME_RTOL = 1e-6       # a time given to the update: a sample to h * this


class FMUSlave(FMUBlockLifecycle, ct.NonlinearIOSystem):
    """An FMI 2.0 Co-Simulation FMU as a discrete-time `NonlinearIOSystem`.

    Parameters
    ----------
    path : str or os.PathLike
        The ``.fmu`` file, checked before anything is extracted or loaded.
    dt : float
        The communication step h (s), > 0: the block's sampling time and
        the step of every ``fmi2DoStep``.
    name : str, optional
        The system's name (python-control's generic ``sys[k]`` if omitted).
    start_values : dict, optional
        ``{variable name: value}`` set before initialization: parameters
        (for the exported FMUs, ``cs_step`` too), start values of states
        and inputs (as ``fmpy.simulate_fmu(start_values=...)``).
    start_time : float, optional
        The initial time t_0 (default 0); the samples are ``t_0 + k h``.
    tempdir : str or os.PathLike, optional
        The parent folder of the unzip folder (``masndo-fmu-*``).
    reset : {'auto', 'state', 'instantiate'}
        How a simulation from t_0 puts the FMU back in its initial state
        (see the module notes): ``'auto'`` restores a saved FMU state if
        the FMU declares ``canGetAndSetFMUstate``, else re-instantiates.
    debug_logging : bool, optional
        Instantiate with ``loggingOn``.

    Attributes
    ----------
    path : pathlib.Path
    model_description : fmpy.model_description.ModelDescription
    input_vrs, output_vrs : tuple of int
        Value references of the inputs and outputs (= states), in order.
    reset_method : {'state', 'instantiate'}
        The reset chosen.
    fixed_step : float or None
        The FMU's fixed step, when it reports one and cannot vary it.
    start_time : float
    n_steps, n_resets : int
        ``fmi2DoStep`` calls and resets so far (work counters).

    Notes
    -----
    Callbacks follow python-control: ``updfcn(t, x, u, params) -> x_next``
    and ``outfcn(t, x, u, params) -> y`` with `x`, ``x_next`` and ``y`` of
    shape (noutputs,) (the state is the outputs) and `u` of shape
    (ninputs,); `params` is ignored.  Both return new arrays.

    `copy` (which `control.interconnect` calls for a duplicate) opens an
    independent block of the same file and options.  `close` releases the
    instance and the folder; calling it again raises `FMUError`; after an
    FMI error has released the block, `close` does nothing.

    Examples
    --------
    >>> with FMUSlave("plant.fmu", dt=0.005, name="p") as p:  # doctest: +SKIP
    ...     T = np.arange(201) * p.dt
    ...     resp = ct.input_output_response(p, T, U, p.initial_state())
    """

    def __init__(self, path, dt, name=None, *, start_values=None,
                 start_time=0.0, tempdir=None, reset="auto",
                 debug_logging=False):
        md = _check_cosimulation_fmu(path)
        h = _check_dt(dt, path)
        fixed = _fixed_step(md)
        if fixed is not None:
            _check_multiple(h, fixed, path)
        method = _reset_method(reset, md, path)
        start = _start_value_plan(md, start_values or {}, path)
        t0 = _check_start_time(start_time)
        self.path = Path(path)
        self.model_description = md
        self.fixed_step = fixed
        self.reset_method = method
        self.start_time = t0
        self._h = h
        self._start = start
        self._options = dict(start_values=dict(start_values or {}),
                             start_time=t0, tempdir=tempdir, reset=reset,
                             debug_logging=bool(debug_logging))

        inputs = [v for v in md.modelVariables
                  if v.causality == "input" and v.type == "Real"]
        outputs = [v for v in md.modelVariables
                   if v.causality == "output" and v.type == "Real"]
        if not outputs:
            raise FMUError(f"FMU file '{path}': has no Real output, so a "
                           f"sampled block of it has no state and nothing to "
                           f"connect. Export the signals to observe with "
                           f"causality=\"output\".")
        self.input_vrs = tuple(v.valueReference for v in inputs)
        self.output_vrs = tuple(v.valueReference for v in outputs)
        names = [v.name for v in outputs]
        super().__init__(self._updfcn, self._outfcn, name=name,
                         states=names, inputs=[v.name for v in inputs],
                         outputs=names, dt=h)
        # the outputs are the values after the last step: no input reaches
        # them within a sample
        self.direct_feedthrough = ()

        self._buffers()
        self._k = 0                 # doSteps since the initial state
        self._last = None           # (k, x bytes, u bytes) of the last step
        self.n_steps = self.n_resets = 0
        folder = extract_fmu(self.path, tempdir)
        self._inst = _Slave(folder, bool(debug_logging))
        self._finalizer = weakref.finalize(self, self._inst.release)
        try:
            self._inst.load(md, self.name or md.modelName, self.path)
            self._bind()
            self._y0 = self._initialize()
            if method == "state":
                self._inst.snapshot = self._inst.fmu.getFMUstate()
        except FMICallException as exc:
            self._fail(exc, t0, release=True)
        except BaseException:
            self._finalizer()
            raise
        self._y = self._y0.copy()

    # -- python-control interface ------------------------------------------

    def _updfcn(self, t, x, u, params=None):
        """``updfcn(t, x, u, params) -> x_next``: one ``fmi2DoStep`` from the
        sample `t`, shape (noutputs,)."""
        x, u = _vector(x), _vector(u)
        if self._inst.fmu is None:
            self._check_open("step")
        k = self._sample_index(t)
        last = self._last
        if last is not None and k == last[0] and x.tobytes() == last[1] \
                and u.tobytes() == last[2]:
            return self._y.copy()        # the step just taken, asked again
        if k == 0 and self._k != 0:
            self._restore()
        elif k != self._k:
            raise self._order_error(t, k)
        if x.shape != self._y.shape or not np.array_equal(x, self._y,
                                                          equal_nan=True):
            raise self._state_error(t, k, x)
        if u.shape != (self._nu,):
            raise FMUError(f"FMU block '{self.name}': the input has shape "
                           f"{u.shape}, expected ({self._nu},) (inputs "
                           f"{list(self.input_labels)}).")
        self._step(k, u)
        self._last = (k, x.tobytes(), u.tobytes())
        return self._y.copy()

    def _outfcn(self, t, x, u, params=None):
        """``outfcn(t, x, u, params) -> y = x``, shape (noutputs,); never
        calls the FMU."""
        return np.array(x, dtype=float).reshape(-1)

    # -- the FMU's position ------------------------------------------------

    def initial_state(self):
        """The initial state, shape (noutputs,): the FMU's outputs right
        after initialization (pass it as ``X0``)."""
        return self._y0.copy()

    @property
    def step_index(self):
        """``fmi2DoStep`` calls since the initial state (None after a step
        the FMU declined)."""
        return self._k

    @property
    def fmu_time(self):
        """The time the FMU is at (None after a step it declined)."""
        return None if self._k is None else self._time(self._k)

    def read_outputs(self):
        """The FMU's outputs now (``fmi2GetReal``), shape (noutputs,)."""
        self._check_open("read its outputs")
        try:
            self._get_real(self._c, self._vr_y, self._ny, self._y_buf)
        except FMICallException as exc:
            self._fail(exc, self.fmu_time)
        return self._yv.copy()

    def reset(self):
        """Put the FMU back in its initial state now (`reset_method`)."""
        self._check_open("reset")
        self._restore()

    # -- lifecycle ---------------------------------------------------------

    @property
    def _failed(self):
        return self._inst.failure is not None

    @property
    def _reopen(self):
        return f"FMUSlave({str(self.path)!r}, dt={self._h!r})"

    @property
    def _time_now(self):
        return self.fmu_time

    def copy(self, name=None, use_prefix_suffix=True):
        """An independent block of the same FMU and options (its own
        instance and folder), closed on its own.  Naming as
        `InputOutputSystem.copy`."""
        self._check_open("copy")
        name = control_adapter.copy_name(self, name, use_prefix_suffix)
        return FMUSlave(self.path, self._h, name, **self._options)

    def __repr__(self):
        state = "closed" if self.closed else f"at t = {self.fmu_time}"
        return (f"<FMUSlave {self.name!r} of {self.path.name}: dt = "
                f"{self._h!r}, {self.ninputs} inputs, {self.noutputs} "
                f"outputs, {state}>")

    # -- private: stepping and resetting -----------------------------------

    def _time(self, k):
        return self.start_time + k * self._h

    def _sample_index(self, t):
        """The k of ``t = t_0 + k h`` (FMUError if `t` is not a sample)."""
        t = float(t)
        r = (t - self.start_time) / self._h
        k = round(r) if math.isfinite(r) else -1
        if k < 0 or abs(t - self._time(k)) > _TIME_RTOL * self._h:
            raise FMUError(
                f"FMU block '{self.name}': the update was called at t = "
                f"{t!r}, which is not a sample time t_0 + k*h (t_0 = "
                f"{self.start_time!r}, h = {self._h!r}). Simulate on "
                f"T = t_0 + h*np.arange(N + 1), e.g. "
                f"T = {self.start_time!r} + {self._h!r} * np.arange(101); "
                f"to start elsewhere, open the block with start_time=...")
        return int(k)

    def _step(self, k, u):
        t, t_next = self._time(k), self._time(k + 1)
        self._k = self._last = None       # unknown until the step is done
        try:
            if self._nu:
                self._uv[:] = u
                self._set_real(self._c, self._vr_u, self._nu, self._u_buf)
            self._do_step(self._c, t, t_next - t, self._no_set_prior)
            self._get_real(self._c, self._vr_y, self._ny, self._y_buf)
        except FMICallException as exc:
            self._fail(exc, t)
        self.n_steps += 1
        self._k = k + 1
        self._y = self._yv.copy()

    def _restore(self):
        """Back to the state right after initialization."""
        self._k = self._last = None
        if self.reset_method == "state":
            try:
                self._fmu.setFMUstate(self._inst.snapshot)
                self._get_real(self._c, self._vr_y, self._ny, self._y_buf)
            except FMICallException as exc:
                self._fail(exc, self.start_time)
            y0 = self._yv.copy()
        else:
            fmu = self._fmu
            try:
                fmu.terminate()
            except FMICallException:
                pass        # the instance is freed next: nothing to keep
            fmu.fmi2FreeInstance(fmu.component)
            fmu.component = None
            try:
                self._inst.instantiate(self.path)
                self._bind()
                y0 = self._initialize()
            except FMICallException as exc:
                self._fail(exc, self.start_time, release=True)
            except BaseException as exc:
                self._release_after(exc)
                raise
        self.n_resets += 1
        self._k = 0
        self._y = y0

    def _initialize(self):
        """setupExperiment, start values, initialization; the outputs."""
        fmu = self._fmu
        fmu.setupExperiment(startTime=self.start_time)
        _apply_start_values(fmu, self._start)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        self._get_real(self._c, self._vr_y, self._ny, self._y_buf)
        return self._yv.copy()

    def _order_error(self, t, k):
        if self._k is None:
            where = ("the FMU declined its last step (fmi2Discard), so it "
                     "can only start again from t_0")
        else:
            where = (f"the FMU is at t = {self._time(self._k)!r} (step "
                     f"{self._k}) and steps forward one sample per update")
        return FMUError(
            f"FMU block '{self.name}': the update was called at t = {t!r} "
            f"(step {k}) but {where}. A Co-Simulation FMU cannot go back to "
            f"an arbitrary time: call the update once per sample, in order; "
            f"a new simulation from t_0 = {self.start_time!r} resets it "
            f"(or call reset()).")

    def _state_error(self, t, k, x):
        what = ("its initial state, the FMU's outputs after initialization"
                if k == 0 else f"the outputs the FMU returned at step {k}")
        return FMUError(
            f"FMU block '{self.name}': the state given to the update at "
            f"t = {t!r} is {np.array2string(np.asarray(x), threshold=8)}, "
            f"not {what}, {np.array2string(self._y, threshold=8)}. The "
            f"state of an FMUSlave is the FMU's outputs and cannot be set: "
            f"pass X0 = block.initial_state() (in an interconnect, its "
            f"slice of X0) and choose the FMU's initial state with "
            f"FMUSlave(..., start_values={{...}}).")

    # -- private: buffers, binding, errors ---------------------------------

    def _buffers(self):
        """ctypes buffers and their numpy views, built once."""
        self._nu, self._ny = len(self.input_vrs), len(self.output_vrs)
        self._vr_u = (fmi2ValueReference * self._nu)(*self.input_vrs)
        self._vr_y = (fmi2ValueReference * self._ny)(*self.output_vrs)
        self._u_buf = (c_double * self._nu)()
        self._y_buf = (c_double * self._ny)()
        self._uv = (np.ctypeslib.as_array(self._u_buf) if self._nu
                    else np.zeros(0))
        self._yv = np.ctypeslib.as_array(self._y_buf)
        # fmi2DoStep's noSetFMUStatePriorToCurrentPoint: a restore of the
        # initial state may follow only with reset='state'.
        self._no_set_prior = (fmi2False if self.reset_method == "state"
                              else fmi2True)

    def _bind(self):
        fmu = self._fmu = self._inst.fmu
        self._c = fmu.component
        self._set_real = fmu.fmi2SetReal
        self._get_real = fmu.fmi2GetReal
        self._do_step = fmu.fmi2DoStep

    def _unbind(self):
        self._fmu = self._c = None
        self._set_real = self._get_real = self._do_step = None

    def _check_open(self, what):
        if self._inst.fmu is not None:
            return
        again = f"Open a new FMUSlave({str(self.path)!r}, dt={self._h!r})."
        if self._inst.failure is not None:
            raise FMUError(f"FMU block '{self.name}' ({self.path.name}) was "
                           f"released after {self._inst.failure}; cannot "
                           f"{what}. {again}")
        raise FMUError(f"FMU block '{self.name}' ({self.path.name}) is "
                       f"closed; cannot {what}. {again}")

    def _release_after(self, exc, after=None):
        """Release instance and folder after `exc`; the block is dead."""
        self._finalizer.detach()
        self._inst.release(after=after)
        self._inst.failure = f"an error ({type(exc).__name__}: {exc})"
        self._unbind()

    def _fail(self, exc, t, release=False):
        """Turn fmpy's FMICallException into FMICallError; release the
        instance first unless the FMU returned fmi2Discard."""
        status = _status_name(exc.status)
        log = self.log
        time = None if t is None else float(t)
        released = release or exc.status != fmi2Discard
        when = f" at t = {time:.6g} s" if time is not None else ""
        fix = ("the instance was freed and its unzip folder removed: fix "
               "what the FMU's log reports (inputs or parameters out of its "
               "range, a step too long for it) and open a new FMUSlave"
               if released else
               "the instance is kept: FMI 2.0 lets a Co-Simulation FMU "
               "decline a step; a new simulation from t_0 resets it")
        err = FMICallError(
            exc.function, status, time, log,
            message=f"FMU block '{self.name}' ({self.path.name}): "
                    f"{exc.function} returned {status}{when} ({fix})")
        if released:
            self._finalizer.detach()
            self._inst.release(after=exc.status)
            self._inst.failure = f"{exc.function} returned {status}{when}"
            self._unbind()
        raise err from exc


class _Slave(FMUInstance):
    """A Co-Simulation instance, with the saved initial FMU state
    (``snapshot``); ``failure`` says why it was released after an error."""

    fmu_class = FMU2Slave
    interface = "coSimulation"

    def __init__(self, folder, debug_logging):
        super().__init__(folder, debug_logging)
        self.snapshot = None
        self.failure = None

    def _before_free(self, fmu, after):
        snapshot, self.snapshot = self.snapshot, None
        if after != fmi2Fatal and snapshot is not None:
            try:
                fmu.freeFMUstate(snapshot)
            except FMICallException:
                pass        # freed with the instance anyway

    def release(self, after=None):
        try:
            return super().release(after)
        finally:
            self.snapshot = None


# -- checks made before anything is extracted ---------------------------------

def _check_cosimulation_fmu(path):
    """`check_fmu` for Co-Simulation; a Model Exchange FMU is sent to
    `FMUPlant`."""
    try:
        return check_fmu(path, "CoSimulation")
    except FMUError as exc:
        try:
            md = read_model_description(str(path), validate=False)
        except Exception:
            raise exc from None
        if md.coSimulation is None and md.modelExchange is not None:
            raise FMUError(
                f"FMU file '{path}': is a Model Exchange FMU (it declares "
                f"no <CoSimulation>), which has no doStep and cannot be a "
                f"sampled Co-Simulation block. Use "
                f"masndo.fmu.FMUPlant({str(path)!r}) for Model Exchange "
                f"(a continuous block integrated by python-control), or "
                f"export the model with Co-Simulation too.") from None
        raise


def _check_dt(dt, path):
    bad = isinstance(dt, (bool, np.bool_))
    try:
        h = float(dt)
    except (TypeError, ValueError):
        bad = True
    if bad or not (math.isfinite(h) and h > 0):
        raise FMUError(f"`dt` for FMU file '{path}' must be the "
                       f"communication step in seconds, a finite number > 0 "
                       f"(python-control's dt=True or dt=0 do not name a "
                       f"step), got {dt!r}; e.g. FMUSlave({str(path)!r}, "
                       f"dt=0.005)")
    return h


def _fixed_step(md):
    """The FMU's own step, if it cannot vary it and reports it."""
    if md.coSimulation.canHandleVariableCommunicationStepSize:
        return None
    step = md.defaultExperiment.stepSize if md.defaultExperiment else None
    if step is None:
        return None
    step = float(step)
    return step if math.isfinite(step) and step > 0 else None


def _check_multiple(h, step, path):
    n = round(h / step)
    if n >= 1 and abs(h - n * step) <= _MULTIPLE_RTOL * h:
        return
    lo = max(1, math.floor(h / step))
    options = sorted({lo * step, (lo + 1) * step})
    raise FMUError(
        f"`dt` = {h!r} for FMU file '{path}' is not a multiple of the FMU's "
        f"fixed step {step!r}: the FMU declares "
        f"canHandleVariableCommunicationStepSize=\"false\" with "
        f"DefaultExperiment stepSize=\"{step!r}\", so a communication "
        f"step must be a whole number of its fixed steps. Choose dt = n * {step!r}, e.g. dt="
        f"{options[0]:.12g} or dt={options[-1]:.12g}.")


def _reset_method(reset, md, path):
    if reset not in RESET_METHODS:
        raise FMUError(f"`reset` must be one of {list(RESET_METHODS)}, not "
                       f"{reset!r}; e.g. reset='auto'")
    can = bool(md.coSimulation.canGetAndSetFMUstate)
    if reset == "auto":
        return "state" if can else "instantiate"
    if reset == "state" and not can:
        raise FMUError(f"FMU file '{path}': reset='state' needs "
                       f"fmi2GetFMUstate/fmi2SetFMUstate, which this FMU "
                       f"does not offer (canGetAndSetFMUstate is false); use "
                       f"reset='instantiate' (or 'auto').")
    return reset


def _check_start_time(start_time):
    try:
        t0 = float(start_time)
    except (TypeError, ValueError):
        t0 = math.nan
    if not math.isfinite(t0):
        raise FMUError(f"`start_time` must be a finite number of seconds, "
                       f"got {start_time!r}; e.g. start_time=0.0")
    return t0


