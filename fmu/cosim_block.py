"""Any FMI 2.0 or FMI 3.0 Co-Simulation FMU as a discrete-time
python-control block.

`FMUSlave` is a `control.NonlinearIOSystem` with ``dt = h`` whose inputs and
outputs are the FMU's variables of causality ``input`` and ``output`` (in
the order of ``ModelVariables``, with their names).  Each sample is one
``fmi2DoStep(t_k, h)`` (``fmi3DoStep``): the inputs are set before it and
held over the step (zero-order hold), the outputs are read after it.

Variables
---------
Every scalar input and output is a float signal, whatever its type and
variability (continuous or discrete):

- FMI 2.0: ``Real``, ``Integer``, ``Enumeration`` and ``Boolean``;
- FMI 3.0: ``Float64``, ``Float32``, ``Int8`` .. ``UInt64``,
  ``Enumeration`` and ``Boolean``.

An integer output is its value as a float, a Boolean output is 1.0 (true)
or 0.0 (false).  Co-Simulation lets every input be set at a communication
point, before the step (discrete inputs too, unlike Model Exchange, which
takes them in event mode only), so each input is set at every sample.  A
float signal feeding an integer input must hold a whole number within the
type's range, one feeding a Boolean input exactly 0.0 or 1.0: anything else
is refused with `FMUError` naming the variable, the value and the time,
before the step (nothing is rounded).  An FMU without continuous states (a
counter, a feedthrough) is a block like any other: its state is its
outputs.

Refused before anything is extracted, each variable named, every problem
listed: ``String`` and ``Binary`` inputs and outputs, FMI 3.0 arrays,
``Clock`` variables and clocked inputs or outputs, and an FMU with no
output at all.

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
exported FMUs' ``Dq[l] = DeltaF^q(x) + d^q``, a feedthrough FMU's outputs)
is read after the step, with the input of the previous sample (as
``fmpy.simulate_fmu`` records it).  The initial state `initial_state` is
the outputs after initialization, with the inputs' start values (set them
with `start_values` to start from u(t0)).  The state cannot be set: the
FMU's initial state is chosen with `start_values`.

Sample times are ``t_k = start_time + k h`` (computed, not accumulated, and
the step sizes ``t_{k+1} - t_k`` as ``fmpy.simulate_fmu`` computes them).
The update checks that it is called in order: at the sample the FMU is at,
with the state it returned last (else `FMUError`).  Called again with the
arguments of the step just taken, it returns that step's result.

FMI 3.0
-------
An FMI 3.0 FMU is opened through `fmpy.fmi3.FMU3Slave`, instantiated with
``eventModeUsed = false`` and ``earlyReturnAllowed = false`` (the FMU
handles its events inside ``fmi3DoStep``), with the same interface,
messages and log books as FMI 2.0.  The outputs of ``fmi3DoStep`` are
checked: ``eventHandlingNeeded`` or ``earlyReturn`` (which the FMU may not
return without event mode and early return) raise `FMUError`, and the
instance is released.

Termination
-----------
An FMU that asks to stop (FMI 3.0: ``terminateSimulation`` from
``fmi3DoStep``; FMI 2.0: a step declined with ``fmi2Discard`` while
``fmi2GetBooleanStatus(fmi2Terminated)`` is true) ends the run as a
result, not an error: the block sets `terminated` (a
`masndo.events.Event` of kind ``'terminate'`` at the FMU's last
successful time, also in `events`), keeps its last outputs and takes no
more steps; `masndo.simulate`'s sampled loop ends the run there.  A driver
that goes on (python-control's ``input_output_response``) gets the held
outputs and one `masndo.errors.EventsIgnoredWarning`.  The next run from
``t_0`` resets the FMU (below) and forgets the termination.

Reset
-----
An update at the initial time ``t_0`` when the FMU has moved on (a second
simulation, ``input_output_response`` run again) first puts the FMU back in
its initial state, so that every simulation from ``t_0`` gives the same
result:

- ``reset='state'``: restore the FMU state captured with
  ``fmi2GetFMUstate`` (``fmi3GetFMUState``) right after initialization;
  chosen by ``'auto'`` when the FMU declares ``canGetAndSetFMUstate``;
- ``reset='instantiate'``: terminate, free the instance, then instantiate
  it and run the same initialization again (the binary stays loaded);
  chosen by ``'auto'`` otherwise.

Any other time going backwards (or a sample skipped) raises `FMUError`.

Communication step
------------------
The block refuses, before anything is extracted, an FMU without
Co-Simulation (a Model Exchange FMU belongs in the continuous
`masndo.fmu.FMUPlant`), ``h <= 0``, and a step the FMU cannot take: an FMU
with ``canHandleVariableCommunicationStepSize="false"`` that reports its
fixed step (``DefaultExperiment stepSize``) accepts only multiples of it.

Lifecycle, errors and logging are those of `masndo.fmu.block.FMUPlant`, on
fmpy's wrappers `fmpy.fmi2.FMU2Slave` and `fmpy.fmi3.FMU3Slave`: one
instance and one unzip folder per block, released by `close` or the context
manager, a `weakref.finalize` safety net, `FMICallError` (function, status,
time, the FMU's log) for an FMI call that fails, after which the instance
is freed and the folder removed (a ``Discard`` status keeps the instance:
the next simulation from ``t_0`` resets it), and the same process-wide log
router.
"""

import math
import os
import weakref
import warnings
from collections.abc import Mapping
from ctypes import byref, c_bool, c_double
from pathlib import Path
from typing import Literal, NoReturn

import numpy as np
import numpy.typing as npt
import control as ct
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (
    FMU2Slave, fmi2ValueReference, fmi2Discard,
    fmi2Fatal, fmi2True, fmi2False, fmi2Terminated, fmi2LastSuccessfulTime)
from fmpy.fmi3 import FMU3Slave, fmi3ValueReference
from fmpy.model_description import read_model_description

from masndo import control_adapter
from masndo.errors import EventsIgnoredWarning, FMUError, FMICallError
from masndo.events import Event
from masndo.fmu.archive import check_fmu, extract_fmu
from masndo.fmu._fmi3 import is_fmi3, status_name3
from masndo.fmu._support import (
    FMUBlockLifecycle, FMUInstance, _apply_start_values,
    _start_value_plan, _vector, input_problems, signal_groups,
    signal_variables, status_name as _status_name2)

__all__ = ["FMUSlave", "RESET_METHODS"]

#: Values of `FMUSlave`'s ``reset`` argument.
RESET_METHODS = ("auto", "state", "instantiate")

_MULTIPLE_RTOL = 1e-9   # h / fixed step must be an integer to within this
_TIME_RTOL = 1e-6       # a time given to the update: a sample to h * this


class FMUSlave(FMUBlockLifecycle, ct.NonlinearIOSystem):
    """An FMI 2.0 or 3.0 Co-Simulation FMU as a discrete-time
    `NonlinearIOSystem`.

    Parameters
    ----------
    path : str or os.PathLike
        The ``.fmu`` file, checked before anything is extracted or loaded.
    dt : float
        The communication step h (s), > 0: the block's sampling time and
        the step of every ``fmi2DoStep`` (``fmi3DoStep``).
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
    fmi_version : {'2.0', '3.0'}
        The FMI version of the FMU (as its description states it).
    input_vrs, output_vrs : tuple of int
        Value references of the inputs and outputs (= states), in order.
    input_types, output_types : tuple of str
        The FMI types of the inputs and outputs (``'Real'``,
        ``'Integer'``, ``'Boolean'``, ``'Float64'``, ``'Int32'`` ...).
    reset_method : {'state', 'instantiate'}
        The reset chosen.
    fixed_step : float or None
        The FMU's fixed step, when it reports one and cannot vary it.
    start_time : float
    n_steps, n_resets : int
        Step calls and resets so far (work counters).
    terminated : masndo.events.Event or None
        The FMU's request to stop in this run (module notes), else None.
    events : list of masndo.events.Event
        The run's events (the termination, if any); `reset_events` empties
        it.

    Raises
    ------
    FMUError
        Before anything is extracted, for an FMU or a setting the block
        cannot use (module notes), every problem listed.

    Notes
    -----
    Callbacks follow python-control: ``updfcn(t, x, u, params) -> x_next``
    and ``outfcn(t, x, u, params) -> y`` with `x`, ``x_next`` and ``y`` of
    shape (noutputs,) (the state is the outputs) and `u` of shape
    (ninputs,); `params` is ignored.  Both return new arrays.  Integer and
    Boolean variables are floats in `u`, `x` and `y`.

    `copy` (which `control.interconnect` calls for a duplicate) opens an
    independent block of the same file and options.  `close` releases the
    instance and the folder; calling it again raises `FMUError`; after an
    FMI error has released the block, `close` does nothing.

    Examples
    --------
    The exported ``paper`` model's Co-Simulation interface, sampled at
    h = 0.01 s for 0.1 s with zero inputs:

    >>> import control as ct
    >>> import numpy as np
    >>> from masndo.fmu import FMUSlave, export_fmu
    >>> path = export_fmu("paper", "paper.fmu")
    >>> with FMUSlave(path, dt=0.01, name="p",
    ...               start_values={"x1[0]": 0.5}) as p:
    ...     print(p.dt, p.reset_method)
    ...     print(p.output_labels[:4])
    ...     T = np.arange(11) * p.dt
    ...     resp = ct.input_output_response(p, T, 0.0, p.initial_state())
    0.01 state
    ['x1[0]', 'x1[1]', 'x2[0]', 'x2[1]']
    >>> print(f"{resp.outputs[0, -1]:.4f}")
    0.5251
    """

    def __init__(self, path: str | os.PathLike[str], dt: float,
                 name: str | None = None, *,
                 start_values: Mapping[str, float | str] | None = None,
                 start_time: float = 0.0,
                 tempdir: str | os.PathLike[str] | None = None,
                 reset: Literal["auto", "state", "instantiate"] = "auto",
                 debug_logging: bool = False) -> None:
        md = _check_cosimulation_fmu(path)
        inputs, outputs = _signal_variables(md, path)
        h = _check_dt(dt, path)
        fixed = _fixed_step(md)
        if fixed is not None:
            _check_multiple(h, fixed, path)
        method = _reset_method(reset, md, path)
        start = _start_value_plan(md, start_values or {}, path)
        t0 = _check_start_time(start_time)
        self.path = Path(path)
        self.model_description = md
        self.fmi_version = "3.0" if is_fmi3(md) else "2.0"
        self.fixed_step = fixed
        self.reset_method = method
        self.start_time = t0
        self._h = h
        self._start = start
        self._options = dict(start_values=dict(start_values or {}),
                             start_time=t0, tempdir=tempdir, reset=reset,
                             debug_logging=bool(debug_logging))

        self.input_vrs = tuple(v.valueReference for v in inputs)
        self.output_vrs = tuple(v.valueReference for v in outputs)
        self.input_types = tuple(v.type for v in inputs)
        self.output_types = tuple(v.type for v in outputs)
        names = [v.name for v in outputs]
        super().__init__(self._updfcn, self._outfcn, name=name,
                         states=names, inputs=[v.name for v in inputs],
                         outputs=names, dt=h)
        # the outputs are the values after the last step: no input reaches
        # them within a sample
        self.direct_feedthrough = ()

        self._api = _FMI3 if is_fmi3(md) else _FMI2
        self._buffers(md, inputs, outputs)
        self._k = 0                 # doSteps since the initial state
        self._last = None           # (k, x bytes, u bytes) of the last step
        self.events: list[Event] = []
        self.terminated: Event | None = None
        self._warned = False
        self.n_steps = self.n_resets = 0
        folder = extract_fmu(self.path, tempdir)
        self._inst = _Slave(folder, bool(debug_logging))
        self._finalizer = weakref.finalize(self, self._inst.release)
        try:
            self._inst.load(md, self.name or md.modelName, self.path)
            self._bind()
            self._y0 = self._initialize()
            if method == "state":
                self._inst.snapshot = self._api.get_state(self._inst.fmu)
        except FMICallException as exc:
            self._fail(exc, t0, release=True)
        except BaseException:
            self._finalizer()
            raise
        self._y = self._y0.copy()

    # -- python-control interface ------------------------------------------

    def _updfcn(self, t, x, u, params=None):
        """``updfcn(t, x, u, params) -> x_next``: one step from the sample
        `t`, shape (noutputs,)."""
        x, u = _vector(x), _vector(u)
        if self._inst.fmu is None:
            self._check_open("step")
        k = self._sample_index(t)
        last = self._last
        if last is not None and k == last[0] and x.tobytes() == last[1] \
                and u.tobytes() == last[2]:
            return self._y.copy()        # the step just taken, asked again
        if self.terminated is not None and k != 0:
            self._held(t)
            return self._y.copy()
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
        self._check_inputs(u, self._time(k))
        self._step(k, u)
        self._last = (k, x.tobytes(), u.tobytes())
        return self._y.copy()

    def _outfcn(self, t, x, u, params=None):
        """``outfcn(t, x, u, params) -> y = x``, shape (noutputs,); never
        calls the FMU."""
        return np.array(x, dtype=float).reshape(-1)

    # -- the FMU's position ------------------------------------------------

    def initial_state(self) -> npt.NDArray[np.float64]:
        """The initial state, shape (noutputs,): the FMU's outputs right
        after initialization (pass it as ``X0``)."""
        return self._y0.copy()

    @property
    def step_index(self) -> int | None:
        """Step calls since the initial state (None after a step the FMU
        declined)."""
        return self._k

    @property
    def fmu_time(self) -> float | None:
        """The time the FMU is at (None after a step it declined)."""
        return None if self._k is None else self._time(self._k)

    def read_outputs(self) -> npt.NDArray[np.float64]:
        """The FMU's outputs now (``fmi2GetReal`` and the getters of the
        other types), shape (noutputs,)."""
        self._check_open("read its outputs")
        try:
            return self._read_outputs()
        except FMICallException as exc:
            self._fail(exc, self.fmu_time)

    def reset(self) -> None:
        """Put the FMU back in its initial state now (`reset_method`)."""
        self._check_open("reset")
        self._restore()

    # -- termination ---------------------------------------------------------

    def reset_events(self) -> None:
        """Forget the termination and the events of the last run (a new
        run; the FMU itself is put back at its initial state by the
        update at ``t_0``)."""
        self.events, self.terminated = [], None
        self._warned = False

    def begin_events(self, t0: float, x0: npt.ArrayLike) -> None:
        """The start of a run of a sampled driver (as `masndo.events`):
        `reset_events`; the update at ``t_0`` resets the FMU itself."""
        self.reset_events()

    def end_events(self) -> None:
        """The end of a run of a sampled driver (nothing to release)."""

    def _held(self, t):
        """An update after the FMU asked to terminate: the outputs are
        held; warn once (the driver did not stop there)."""
        if self._warned:
            return
        self._warned = True
        warnings.warn(
            f"FMU block '{self.name}' ({self.path}) asked to terminate the "
            f"simulation at t = {self.terminated.time:.9g} s, but the run "
            f"goes on (update at t = {float(t):.9g} s): its outputs are "
            f"held at their last values from there. Simulate with "
            f"masndo.simulate, whose sampled loop ends the run at the "
            f"termination (result.terminated)", EventsIgnoredWarning,
            stacklevel=3)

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

    def copy(self, name: str | None = None,
             use_prefix_suffix: bool = True) -> "FMUSlave":
        """An independent block of the same FMU and options (its own
        instance and folder), closed on its own.  Naming as
        `InputOutputSystem.copy`."""
        self._check_open("copy")
        name = control_adapter.copy_name(self, name, use_prefix_suffix)
        return FMUSlave(self.path, self._h, name, **self._options)

    def __repr__(self):
        state = "closed" if self.closed else f"at t = {self.fmu_time}"
        return (f"<FMUSlave {self.name!r} of {self.path.name} (FMI "
                f"{self.fmi_version}): dt = {self._h!r}, {self.ninputs} "
                f"inputs, {self.noutputs} outputs, {state}>")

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

    def _check_inputs(self, u, t):
        """Refuse, before the step, values an integer or Boolean input
        cannot take (every such input listed)."""
        input_problems(self._in_groups, u, (
            f"FMU block '{self.name}' ({self.path.name}), the step from "
            f"t = {t!r} not taken: the inputs at t = {t!r}"))

    def _step(self, k, u):
        t, t_next = self._time(k), self._time(k + 1)
        self._k = self._last = None       # unknown until the step is done
        try:
            for g in self._in_groups:
                g.store(u)
                g.call(self._c)
            flags = self._do_step(t, t_next - t)
            if flags is not None:
                self._check_step_flags(flags, t, t_next)
            if self.terminated is None:
                y = self._read_outputs()
        except FMICallException as exc:
            if not self._declined_to_terminate(exc, t):
                self._fail(exc, t)
        self.n_steps += 1
        self._k = k + 1
        if self.terminated is None:
            self._y = y

    def _terminate(self, t_stop):
        """The FMU asked to stop at `t_stop`: record it; the block keeps
        its last outputs and takes no more steps in this run."""
        self.terminated = Event(time=float(t_stop), block=self.name,
                                kind="terminate")
        self.events.append(self.terminated)

    def _declined_to_terminate(self, exc, t):
        """After a doStep that returned Discard: True (and the run
        terminated) if the FMU asks to stop (FMI 3.0: the step's
        ``terminateSimulation``; FMI 2.0: ``fmi2Terminated`` from
        ``fmi2GetBooleanStatus``), at its last successful time."""
        if exc.status != fmi2Discard:
            return False
        if self._api.fmi3:
            last = getattr(exc, "last_successful_time", None)
            if last is None:
                return False
            self._terminate(last)
            return True
        if exc.function != "fmi2DoStep":
            return False
        try:
            if not self._fmu.getBooleanStatus(fmi2Terminated):
                return False
        except (FMICallException, AttributeError, OSError):
            return False
        try:
            last = float(self._fmu.getRealStatus(fmi2LastSuccessfulTime))
        except (FMICallException, AttributeError, OSError, TypeError):
            last = float(t)
        self._terminate(last)
        return True

    def _read_outputs(self):
        y = np.empty(self._ny)
        for g in self._out_groups:
            g.read_into(self._c, y)
        return y

    def _restore(self):
        """Back to the state right after initialization."""
        self._k = self._last = None
        self.reset_events()
        if self.reset_method == "state":
            try:
                self._api.set_state(self._fmu, self._inst.snapshot)
                y0 = self._read_outputs()
            except FMICallException as exc:
                self._fail(exc, self.start_time)
        else:
            fmu = self._fmu
            try:
                fmu.terminate()
            except FMICallException:
                pass        # the instance is freed next: nothing to keep
            self._api.free_instance(fmu)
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
        """Start values, initialization; the outputs."""
        fmu = self._fmu
        if self._api.fmi3:
            _apply_start_values(fmu, self._start)
            fmu.enterInitializationMode(startTime=self.start_time)
        else:
            fmu.setupExperiment(startTime=self.start_time)
            _apply_start_values(fmu, self._start)
            fmu.enterInitializationMode()
        fmu.exitInitializationMode()   # FMI 3.0 without event mode: Step Mode
        return self._read_outputs()

    def _check_step_flags(self, flags, t, t_next):
        """``fmi3DoStep``'s outputs: refuse what cannot happen without
        event mode and early return, stop where the FMU asks to."""
        event, terminate, early, last = flags
        where = (f"FMU block '{self.name}' ({self.path.name}): fmi3DoStep "
                 f"from t = {t!r} to {t_next!r}")
        if terminate:
            self._terminate(last)
            return
        problems = []
        if event:
            problems.append(
                "it returned eventHandlingNeeded = true, although it was "
                "instantiated with eventModeUsed = false (FMI 3.0, "
                "fmi3DoStep: an FMU without event mode handles its events "
                "inside the step)")
        if early:
            problems.append(
                f"it returned earlyReturn = true (lastSuccessfulTime = "
                f"{last!r}), although it was instantiated with "
                f"earlyReturnAllowed = false")
        if problems:
            err = FMUError(problems + [
                "the FMU does not follow the FMI 3.0 standard here; the "
                "instance was freed. Report it to the FMU's tool, or use "
                "its Model Exchange interface (masndo.fmu.FMUPlant)"],
                header=f"{where}:")
            self._release_after(err)
            raise err

    def _order_error(self, t, k):
        if self._k is None:
            where = ("the FMU declined its last step (Discard), so it can "
                     "only start again from t_0")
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

    def _buffers(self, md, inputs, outputs):
        """ctypes buffers and their numpy views, one group per FMI type,
        built once."""
        self._nu, self._ny = len(inputs), len(outputs)
        self._in_groups = signal_groups(md, inputs, range(len(inputs)),
                                        False)
        self._out_groups = signal_groups(md, outputs, range(len(outputs)),
                                         True)
        # noSetFMUStatePriorToCurrentPoint: a restore of the initial state
        # may follow only with reset='state'.
        self._no_set_prior = self._api.boolean(self.reset_method != "state")

    def _bind(self):
        fmu = self._fmu = self._inst.fmu
        self._c = fmu.component
        for g in self._in_groups + self._out_groups:
            g.bind(fmu)
        self._do_step = self._api.do_step(fmu, self._no_set_prior)

    def _unbind(self):
        self._fmu = self._c = None
        self._do_step = None
        for g in self._in_groups + self._out_groups:
            g.bind(None)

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

    def _fail(self, exc: FMICallException, t: float | None,
              release: bool = False) -> NoReturn:
        """Turn fmpy's FMICallException into FMICallError; release the
        instance first unless the FMU returned Discard."""
        status = self._api.status_name(exc.status)
        time = None if t is None else float(t)
        released = release or exc.status != fmi2Discard
        when = f" at t = {time:.6g} s" if time is not None else ""
        log = self.log
        fix = ("the instance was freed and its unzip folder removed: fix "
               "what the FMU's log reports (inputs or parameters out of its "
               "range, a step too long for it) and open a new FMUSlave"
               if released else
               "the instance is kept: FMI lets a Co-Simulation FMU "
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


# -- the two FMI versions ----------------------------------------------------

class _FMI2:
    """What differs in FMI 2.0: boolean flags, doStep, FMU states."""

    fmi3 = False
    vr_type = fmi2ValueReference
    status_name = staticmethod(_status_name2)

    @staticmethod
    def boolean(flag):
        return fmi2True if flag else fmi2False

    @staticmethod
    def do_step(fmu, no_set_prior):
        f, c = fmu.fmi2DoStep, fmu.component

        def do_step(t, h):
            f(c, t, h, no_set_prior)
        return do_step

    @staticmethod
    def get_state(fmu):
        return fmu.getFMUstate()

    @staticmethod
    def set_state(fmu, state):
        fmu.setFMUstate(state)

    @staticmethod
    def free_state(fmu, state):
        fmu.freeFMUstate(state)

    @staticmethod
    def free_instance(fmu):
        fmu.fmi2FreeInstance(fmu.component)


class _FMI3:
    """What differs in FMI 3.0: doStep's outputs, FMU states."""

    fmi3 = True
    vr_type = fmi3ValueReference
    status_name = staticmethod(status_name3)

    @staticmethod
    def boolean(flag):
        return c_bool(flag)

    @staticmethod
    def do_step(fmu, no_set_prior):
        f, c = fmu.fmi3DoStep, fmu.component
        event, terminate, early = c_bool(), c_bool(), c_bool()
        last = c_double()
        refs = (byref(event), byref(terminate), byref(early), byref(last))

        def do_step(t, h):
            try:
                f(c, t, h, no_set_prior, *refs)
            except FMICallException as exc:
                if terminate.value:        # Discard with terminateSimulation
                    exc.last_successful_time = last.value
                raise
            if event.value or terminate.value or early.value:
                return (event.value, terminate.value, early.value,
                        last.value)
            return None
        return do_step

    @staticmethod
    def get_state(fmu):
        return fmu.getFMUState()

    @staticmethod
    def set_state(fmu, state):
        fmu.setFMUState(state)

    @staticmethod
    def free_state(fmu, state):
        fmu.freeFMUState(state)

    @staticmethod
    def free_instance(fmu):
        fmu.fmi3FreeInstance(fmu.component)


class _Slave(FMUInstance):
    """A Co-Simulation instance (FMI 2.0 or 3.0), with the saved initial
    FMU state (``snapshot``); ``failure`` says why it was released after
    an error."""

    fmu_class = FMU2Slave
    fmu_class3 = FMU3Slave
    interface = "coSimulation"

    def __init__(self, folder, debug_logging):
        super().__init__(folder, debug_logging)
        self.snapshot = None
        self.failure = None

    def _before_free(self, fmu, after):
        snapshot, self.snapshot = self.snapshot, None
        if after != fmi2Fatal and snapshot is not None:
            api = _FMI3 if self.fmi3 else _FMI2
            try:
                api.free_state(fmu, snapshot)
            except FMICallException:
                pass        # freed with the instance anyway

    def release(self, after=None):
        try:
            return super().release(after)
        finally:
            self.snapshot = None


# -- checks made before anything is extracted ---------------------------------

def _signal_variables(md, path):
    """The inputs and outputs that are signals, in ModelVariables order
    (`masndo.fmu._support.signal_variables`); an FMU without outputs is
    refused too."""
    _, inputs, outputs = signal_variables(md, path, "FMUSlave")
    if not outputs:
        raise FMUError(f"FMU file '{path}': has no output, so a sampled "
                       f"block of it has no state and nothing to connect. "
                       f"Export the signals to observe with "
                       f"causality=\"output\".")
    return inputs, outputs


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
        calls = ("fmi3GetFMUState/fmi3SetFMUState" if is_fmi3(md) else
                 "fmi2GetFMUstate/fmi2SetFMUstate")
        attr = "canGetAndSetFMUState" if is_fmi3(md) else \
            "canGetAndSetFMUstate"
        raise FMUError(f"FMU file '{path}': reset='state' needs "
                       f"{calls}, which this FMU does not offer ({attr} is "
                       f"false); use reset='instantiate' (or 'auto').")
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


