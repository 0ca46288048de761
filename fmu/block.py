"""Any FMI 2.0 or FMI 3.0 Model Exchange FMU as a continuous python-control
block, with its events.

`FMUPlant` is a `control.NonlinearIOSystem` whose states are the FMU's
continuous states (named after the state variables its ``Derivatives`` list
points to, in that order), whose inputs and outputs are its variables of
causality ``input`` and ``output`` (in the order of ``ModelVariables``, with
their names).  The update function sets time, states and inputs and returns
the derivatives, the output function returns the outputs; between events
both are pure in ``(t, x, u)``, so python-control and scipy may call them
at trial points in any order.

Variables
---------
Every scalar input and output is a float signal, whatever its type:

- FMI 2.0: ``Real``, ``Integer``, ``Enumeration`` and ``Boolean``;
- FMI 3.0: ``Float64``, ``Float32``, ``Int8`` .. ``UInt64``,
  ``Enumeration`` and ``Boolean``.

An integer output is its value as a float, a Boolean output 1.0 (true) or
0.0 (false).  Continuous real inputs (``Real``/``Float64``/``Float32`` of
variability ``continuous``) are set at every evaluation, as before.  Every
other input (discrete reals, integers, Booleans: FMI lets them be set in
event mode only) is a *discrete input*, listed in `discrete_inputs`: its
value is taken only in `update_discrete`, at event instants (the event
drivers run an event iteration where a sample or an event sets them);
between events the block uses the value last set (the start value until
the first event).  A float feeding an integer input must be a whole number
within the type's range, one feeding a Boolean input 0.0 or 1.0: anything
else raises `FMUError` naming the variable, the value and the time
(nothing is rounded).

Refused before anything is extracted, every variable named: ``String`` and
``Binary`` inputs and outputs, FMI 3.0 arrays (variables with
``<Dimension>``) as inputs, outputs or states, and FMI 3.0 ``Clock``
variables (clocked partitions are not supported).  An FMU without
continuous states (a counter, a feedthrough) is a static block (no events)
or a block whose outputs change at events only.

Events
------
The block speaks the event protocol of `masndo.events`, as the FMI 2.0
Model Exchange master algorithm does (FMI 2.0.4, section 3.2.3; FMI 3.0's
is the same with ``fmi3UpdateDiscreteStates``): `event_indicators` reads
``fmi2GetEventIndicators``, `next_event_time` is the ``nextEventTime`` the
last event iteration left (``inf`` if not defined), `completed_step` calls
``fmi2CompletedIntegratorStep`` unless the FMU declares
``completedIntegratorStepNotNeeded`` (FMI 3.0: only if it declares
``needsCompletedIntegratorStep``), `enter_event_mode` calls
``fmi2EnterEventMode``, `update_discrete` sets every input and calls
``fmi2NewDiscreteStates`` once, and `leave_event_mode` calls
``fmi2EnterContinuousTimeMode`` and re-reads the continuous states where
``valuesOfContinuousStatesChanged``.  ``switches`` is True for an FMU
with event indicators, a time event after initialization, discrete inputs
or discrete outputs; ``has_events`` is True for those and for an FMU that
only needs completed integrator steps (its equations stay continuous, so
`masndo.analysis.linearize` may still linearise it).  An FMU with none of
these is a plain continuous block, evaluated exactly as before.

`begin_events` (called by a driver before its first step) resets an
instance that has run since its initialization (``fmi2Reset`` /
``fmi3Reset``, then the same initialization: start values, start time,
event iteration), so every run starts from the same discrete state;
`end_events` ends the run.

In event mode (between `enter_event_mode` and `leave_event_mode`) the
states are the FMU's own (FMI does not let them be set there): `output`
and `dynamics` take the continuous inputs from `u` and ignore `t` and `x`.
Every event forgets the cached values, so an evaluation after an event
reflects the new discrete state.  A block with events must be run by an
event-aware driver (``masndo.hybrid_response``, `masndo.simulate` and the
sampled loop): python-control's ``input_output_response`` knows nothing of
events (there, discrete inputs keep the values last set, the start values,
and no event is handled), so a switching FMU evaluated after its start
time while no driver runs it warns once with
`masndo.errors.EventsIgnoredWarning`.  A stateless FMU with continuous
inputs only and no events is a plain static block there.

Instances, cache, errors
------------------------
The block sits on fmpy's wrappers (`fmpy.fmi2.FMU2Model`,
`fmpy.fmi3.FMU3Model`, their one-to-one ``fmi2*``/``fmi3*`` layer with
value-reference arrays built once); it owns one FMU instance and one unzip
folder, released by `FMUPlant.close` or the context manager (terminate,
free the instance, remove the folder).  A `weakref.finalize` safety net
releases them if a block is garbage-collected unclosed; nothing relies on
``__del__``.

Purity and speed: the instance remembers the last ``(t, x, u)`` it was given
and the derivatives, outputs and event indicators computed there.  A call
compares its arguments with them exactly (``t`` by value, ``x`` and ``u`` by
their bytes), sets only what differs and reuses what is still valid.
python-control evaluates each block's outputs several times per right-hand
side (its static-I/O loop), the last time with the arguments of the
right-hand side call that follows, so most calls cost one comparison.

Errors: an FMI call that returns ``fmi2Error`` or ``fmi2Fatal`` raises
`FMICallError` naming the function, the status, the time and the FMU's log
messages; the instance is freed first and the folder removed (after
``fmi2Fatal`` the instance is not freed, as FMI 2.0 forbids any further call,
but the library is unloaded and the folder removed).  ``fmi2Discard`` raises
`FMICallError` too but keeps the instance, which FMI 2.0 leaves usable.

Log messages: an FMI 2.0 FMU's logger is variadic, so fmpy formats its
messages in a small C proxy (``fmpy.logging.addLoggerProxy``) that forwards
them to one process-wide Python function.  Every block installs the same
router, which files each message under its instance (by
``componentEnvironment``) and prints the messages of other fmpy instances
as fmpy does.  Code that later installs its own fmpy logger
(``fmpy.simulate_fmu(logger=...)``) takes the proxy over until the next
block is created.  FMI 3.0 messages come through a plain ctypes callback
(`masndo.fmu._fmi3.LOG_MESSAGE`) into the same per-instance books.
"""

import math
import os
import warnings
import weakref
from collections.abc import Mapping
from ctypes import c_double, c_uint
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import control as ct
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (
    FMU2Model, fmi2ValueReference, fmi2Real,
    fmi2Error, fmi2Fatal)
from fmpy.fmi3 import FMU3Model

from masndo import control_adapter
from masndo.errors import (
    EventsIgnoredWarning, FMUError, FMICallError, SimulationError)
from masndo.events import MAX_EVENT_ITERATIONS
from masndo.fmu.archive import check_fmu, extract_fmu
from masndo.fmu._fmi3 import REAL_TYPES, is_fmi3, status_name3
from masndo.fmu._support import (
    STATUS_NAMES, FMUBlockLifecycle, FMUInstance, _apply_start_values,
    _start_value_plan, _vector, input_problems, signal_groups,
    signal_variables, status_name)

__all__ = ["FMUPlant", "STATUS_NAMES"]

_FLOAT = np.dtype(float)

_CONTINUOUS, _EVENT, _TERMINATED = "continuous", "event", "terminated"

# The calls that differ between FMI 2.0 and 3.0 by name only (same
# arguments): {our name: (fmi2 name, fmi3 name)}.
_CALLS = {
    "set_time": ("fmi2SetTime", "fmi3SetTime"),
    "set_states": ("fmi2SetContinuousStates", "fmi3SetContinuousStates"),
    "get_states": ("fmi2GetContinuousStates", "fmi3GetContinuousStates"),
    "get_derivatives": ("fmi2GetDerivatives",
                        "fmi3GetContinuousStateDerivatives"),
    "get_indicators": ("fmi2GetEventIndicators", "fmi3GetEventIndicators"),
    "enter_event": ("fmi2EnterEventMode", "fmi3EnterEventMode"),
    "enter_continuous": ("fmi2EnterContinuousTimeMode",
                         "fmi3EnterContinuousTimeMode"),
}


@control_adapter.evaluates_itself("_update", "_output")
class FMUPlant(FMUBlockLifecycle, ct.NonlinearIOSystem):
    """An FMI 2.0 or 3.0 Model Exchange FMU as a continuous
    `NonlinearIOSystem`.

    Parameters
    ----------
    path : str or os.PathLike
        The ``.fmu`` file.  It is checked before anything is extracted or
        loaded (`masndo.fmu.archive.check_fmu`, then its variables); a file
        that cannot be used raises `FMUError` naming the problem and the
        fix.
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
    fmi_version : {'2.0', '3.0'}
    state_vrs, input_vrs, output_vrs, derivative_vrs : tuple of int
        Value references, in the order of states, inputs, outputs.
    has_events : bool
        Whether the block is an event source (module docstring).
    switches : bool
        Whether its discrete state can change (event indicators, time
        events, discrete inputs or outputs); False for an FMU that is an
        event source only because it needs completed integrator steps.
    n_event_indicators : int
        The FMU's number of event indicators.
    discrete_inputs : tuple of int
        The indices (into ``input_labels``) of the inputs set only at
        events (`update_discrete`).
    discrete_outputs : tuple of int
        The indices (into ``output_labels``) of the outputs that change
        only at events (discrete or integer or Boolean variables).
    needs_completed_step : bool
        Whether `completed_step` calls ``fmi2CompletedIntegratorStep``.
    terminated : bool
        True once the FMU asked to terminate (``terminateSimulation``).

    Raises
    ------
    FMUError
        Before anything is extracted: a file that cannot be used (not an
        FMI 2.0 or 3.0 Model Exchange FMU with a binary for this
        platform, `check_fmu`), variables that cannot be signals (module
        docstring), `start_values` naming no settable variable or not
        converting to its type (every problem listed).  At
        initialization: the FMU asks to terminate, or its event iteration
        does not settle.
    FMICallError
        An FMI call of the initialization fails (the instance and its
        folder are released first).

    Notes
    -----
    Callbacks follow python-control: ``updfcn(t, x, u, params) -> dx`` and
    ``outfcn(t, x, u, params) -> y`` with `x` of shape (nstates,), `u` of
    shape (ninputs,), ``dx`` of shape (nstates,) and ``y`` of shape
    (noutputs,); `params` is ignored (set FMU parameters with
    `start_values`).  Both return new arrays.

    The FMU is initialized, its event iteration at the start time run, then
    it is in continuous-time mode.  Events, discrete inputs and the event
    protocol: see the module docstring.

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
    The exported ``paper`` model as a plant, started at ``x1[0] = 0.5``
    and run for 0.1 s with zero inputs:

    >>> import control as ct
    >>> import numpy as np
    >>> from masndo.fmu import FMUPlant, export_fmu
    >>> path = export_fmu("paper", "paper.fmu")
    >>> with FMUPlant(path, name="plant",
    ...               start_values={"x1[0]": 0.5}) as plant:
    ...     print(plant.fmi_version, plant.has_events)
    ...     print(plant.input_labels)
    ...     print(plant.state_labels)
    ...     x0 = plant.initial_state()
    ...     T = np.linspace(0.0, 0.1, 11)
    ...     resp = ct.input_output_response(plant, T, 0.0, x0)
    2.0 False
    ['u[0]', 'u[1]', 'd1[0]', 'd1[1]', 'd2[0]', 'd2[1]']
    ['x1[0]', 'x1[1]', 'x2[0]', 'x2[1]']
    >>> print(f"{resp.outputs[0, -1]:.4f}")
    0.5251
    >>> plant.closed
    True
    """

    # what the instance holds is still valid there (`_forget` clears them)
    _dx_ok: bool
    _y_ok: bool
    _z_ok: bool

    def __init__(self, path: str | os.PathLike[str], name: str | None = None,
                 *, start_values: Mapping[str, float | str] | None = None,
                 start_time: float = 0.0,
                 tempdir: str | os.PathLike[str] | None = None,
                 debug_logging: bool = False) -> None:
        md = check_fmu(path, "ModelExchange")
        states, inputs, outputs = signal_variables(md, path, "FMUPlant")
        start = _start_value_plan(md, start_values or {}, path)
        self.path = Path(path)
        self.model_description = md
        self.fmi_version = "3.0" if is_fmi3(md) else "2.0"
        self._fmi3 = is_fmi3(md)
        self._options: dict[str, Any] = dict(
            start_values=dict(start_values or {}),
            start_time=float(start_time), tempdir=tempdir,
            debug_logging=bool(debug_logging))

        self.state_vrs = tuple(v.valueReference for v in states)
        self.derivative_vrs = tuple(u.variable.valueReference
                                    for u in md.derivatives)
        self.input_vrs = tuple(v.valueReference for v in inputs)
        self.output_vrs = tuple(v.valueReference for v in outputs)
        self.discrete_inputs = tuple(
            i for i, v in enumerate(inputs) if not _continuous_real(v))
        self.discrete_outputs = tuple(
            i for i, v in enumerate(outputs) if not _continuous_real(v))
        self.n_event_indicators = int(md.numberOfEventIndicators or 0)
        self.needs_completed_step = bool(
            md.modelExchange.needsCompletedIntegratorStep)

        super().__init__(self._updfcn, self._outfcn, name=name,
                         states=[v.name for v in states],
                         inputs=[v.name for v in inputs],
                         outputs=[v.name for v in outputs], dt=0)
        self.direct_feedthrough = _feedthrough(md, inputs)

        self._buffers(md, inputs, outputs)
        self._mode = _CONTINUOUS
        self._next_time = math.inf
        self._changed = False
        self._start = start
        self._t0 = float(start_time)
        self._ran = False           # moved on since the initialization
        self._driven = False        # between begin_events and end_events
        self._warned = False
        self._watch = False         # warn at the next evaluation after t0
        folder = extract_fmu(self.path, tempdir)
        self._inst = _Instance(folder, self._options["debug_logging"])
        self._finalizer = weakref.finalize(self, self._inst.release)
        try:
            self._inst.load(md, self.name or md.modelName, self.path)
            self._bind()
            self._x0 = self._initialize()
        except FMICallException as exc:
            self._fail(exc, float(start_time), release=True)
        except BaseException:
            self._unbind()
            self._finalizer()
            raise
        self.switches = bool(
            self.n_event_indicators or self.discrete_inputs
            or self.discrete_outputs or math.isfinite(self._next_time))
        self.has_events = self.switches or self.needs_completed_step
        self._watch = self.switches

    # -- python-control interface ------------------------------------------

    def _update(self, t, x, u):
        """dx/dt at ``(t, x, u)`` (float arrays), from the cache if valid."""
        if type(x) is not np.ndarray or type(u) is not np.ndarray \
                or x.dtype != _FLOAT or u.dtype != _FLOAT:
            x, u = _vector(x), _vector(u)          # keys compare bytes
        if self._dx_ok and t == self._t and x.tobytes() == self._xb \
                and u.tobytes() == self._ub:
            return self._dx.copy()
        if self._watch and t > self._t0:
            self._events_ignored(t)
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
        if type(x) is not np.ndarray or type(u) is not np.ndarray \
                or x.dtype != _FLOAT or u.dtype != _FLOAT:
            x, u = _vector(x), _vector(u)          # keys compare bytes
        if self._y_ok and t == self._t and x.tobytes() == self._xb \
                and u.tobytes() == self._ub:
            return self._y.copy()
        if self._watch and t > self._t0:
            self._events_ignored(t)
        self._load(t, x, u)
        if not self._y_ok:
            if self._ny:
                try:
                    if self._y_simple:
                        self._get_real(self._c, self._vr_y, self._ny,
                                       self._y_buf)
                    else:
                        for g in self._y_groups:
                            g.read_into(self._c, self._y)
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

    def _events_ignored(self, t):
        """Warn, once, that a switching FMU is evaluated after its start
        time with no event-aware driver running it."""
        self._watch, self._warned = False, True
        when = self._next_time
        parts = [f"{self.n_event_indicators} event indicator(s)",
                 (f"time events (the next at t = {when:.6g} s)"
                  if math.isfinite(when) else "no time event scheduled"),
                 f"{len(self.discrete_inputs)} discrete input(s)",
                 f"{len(self.discrete_outputs)} discrete output(s)"]
        warnings.warn(
            f"FMU block '{self.name}' ({self.path}) has events "
            f"({', '.join(parts)}) but is evaluated at t = {float(t):.6g} s "
            f"by a driver that does not handle them (e.g. python-control's "
            f"input_output_response): no state or time event is handled "
            f"and its discrete inputs keep the values last set, so the "
            f"result is not the FMU's. Simulate it with masndo.simulate "
            f"(a loop) or masndo.hybrid_response (a system), which run "
            f"the FMI event iteration", EventsIgnoredWarning, stacklevel=4)

    def dynamics(self, t: float, x: npt.ArrayLike, u: npt.ArrayLike,
                 params: Mapping[str, Any] | None = None
                 ) -> npt.NDArray[np.float64]:
        """The derivatives dx/dt at ``(t, x, u)``, shape (nstates,)."""
        return self._updfcn(t, x, u)

    def output(self, t: float, x: npt.ArrayLike, u: npt.ArrayLike,
               params: Mapping[str, Any] | None = None
               ) -> npt.NDArray[np.float64]:
        """The outputs y at ``(t, x, u)``, shape (noutputs,)."""
        return self._outfcn(t, x, u)

    # -- the event protocol (masndo.events) ----------------------------------

    def event_indicators(self, t: float, x: npt.ArrayLike,
                         u: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """The event indicators at ``(t, x, u)``, shape
        (n_event_indicators,) (``fmi2GetEventIndicators``)."""
        xv, uv = _vector(x), _vector(u)
        if self._z_ok and t == self._t and xv.tobytes() == self._xb \
                and uv.tobytes() == self._ub:
            return self._z.copy()
        self._load(t, xv, uv)
        if not self._z_ok:
            if self._nz:
                try:
                    self._get_indicators(self._c, self._z_buf, self._nz)
                except FMICallException as exc:
                    self._fail(exc, t)
            self._z_ok = True
        return self._z.copy()

    def next_event_time(self) -> float:
        """The time event the FMU has scheduled (``nextEventTime`` of the
        last event iteration), ``math.inf`` if none."""
        return self._next_time

    def begin_events(self, t0: float, x0: npt.ArrayLike) -> None:
        """Start a run of an event-aware driver (`masndo.events`).

        An instance that has moved on since its initialization (evaluated
        at a time other than its start time, or had an event) is reset
        (``fmi2Reset`` / ``fmi3Reset``) and initialized again exactly as
        the constructor did: the same start values and start time, the
        same event iteration; the default initial state is kept.  Then the
        block is driven (no `masndo.errors.EventsIgnoredWarning`) until
        `end_events`.  `t0` and `x0` are the run's; the FMU's discrete
        state does not depend on them (the driver's first event iteration
        at `t0` sets the discrete inputs).
        """
        self._check_open("begin a run")
        if self._ran or self._mode != _CONTINUOUS:
            self._forget()
            try:
                self._fmu.reset()
                self._initialize()
            except FMICallException as exc:
                self._fail(exc, self._t0)
            self._mode = _CONTINUOUS
            self._changed = False
            self._ran = False
        self._forget()
        self._driven, self._watch = True, False

    def end_events(self) -> None:
        """End the driver's run: the block is no longer driven.  A run that
        failed inside an event iteration leaves the instance in event
        mode: it is returned to continuous-time mode (the next run resets
        it all the same), so the block evaluates at ``(t, x, u)`` again."""
        self._driven = False
        self._watch = self.switches and not self._warned
        if self._mode == _EVENT and not self.closed and not self._failed:
            try:
                self._enter_continuous(self._c)
                self._mode = _CONTINUOUS
            except FMICallException:
                pass                # left for begin_events to reset
            self._forget()

    def completed_step(self, t: float, x: npt.ArrayLike,
                       u: npt.ArrayLike) -> tuple[bool, bool]:
        """``fmi2CompletedIntegratorStep`` at the end point ``(t, x, u)`` of
        an accepted step (nothing if the FMU does not need it).

        Returns
        -------
        (enter_event_mode, terminate) : (bool, bool)
        """
        if not self.needs_completed_step:
            return False, False
        x, u = _vector(x), _vector(u)
        self._require(_CONTINUOUS, "completed_step", t)
        self._load(t, x, u)
        self._ran = True
        try:
            enter, terminate = self._fmu.completedIntegratorStep(True)
        except FMICallException as exc:
            self._fail(exc, t)
        self._dx_ok = self._y_ok = self._z_ok = False
        if terminate:
            self._mode = _TERMINATED
        return bool(enter), bool(terminate)

    def enter_event_mode(self, t: float, x: npt.ArrayLike,
                         u: npt.ArrayLike) -> None:
        """Start an event at ``(t, x, u)``: set time, states and the
        continuous inputs, then ``fmi2EnterEventMode``."""
        x, u = _vector(x), _vector(u)
        self._require(_CONTINUOUS, "enter_event_mode", t)
        self._load(t, x, u)
        self._ran = True
        try:
            self._enter_event(self._c)
        except FMICallException as exc:
            self._fail(exc, t)
        self._mode = _EVENT
        self._changed = False
        self._t = self._xb = None       # no cache in event mode
        self._dx_ok = self._y_ok = self._z_ok = False

    def update_discrete(self, t: float, x: npt.ArrayLike,
                        u: npt.ArrayLike) -> tuple[bool, bool]:
        """One round of the event iteration: set every input (the discrete
        inputs only here), then ``fmi2NewDiscreteStates``.

        Returns
        -------
        (again, terminate) : (bool, bool)
            ``newDiscreteStatesNeeded`` and ``terminateSimulation``.
        """
        u = _vector(u)
        self._require(_EVENT, "update_discrete", t)
        input_problems(self._ud_groups, u, (
            f"FMU block '{self.name}' ({self.path.name}): discrete inputs "
            f"at t = {float(t):.6g} s"))
        try:
            self._write_inputs(u)
            for g in self._ud_groups:
                g.store(u)
                g.call(self._c)
            (again, terminate, _nominals, changed, defined,
             when) = self._new_discrete()
        except FMICallException as exc:
            self._fail(exc, t)
        self._changed = self._changed or bool(changed)
        self._next_time = float(when) if defined else math.inf
        self._dx_ok = self._y_ok = self._z_ok = False
        if terminate:
            self._mode = _TERMINATED
        return bool(again), bool(terminate)

    def leave_event_mode(self, t: float) -> npt.NDArray[np.float64] | None:
        """End the event (``fmi2EnterContinuousTimeMode``).

        Returns
        -------
        ndarray or None
            The FMU's new continuous states, shape (nstates,), where the
            event changed them (``valuesOfContinuousStatesChanged``), else
            None.
        """
        self._require(_EVENT, "leave_event_mode", t)
        try:
            self._enter_continuous(self._c)
            x = None
            if self._changed and self._nx:
                buf = (c_double * self._nx)()
                self._get_states(self._c, buf, self._nx)
                x = np.array(buf[:], dtype=float)
        except FMICallException as exc:
            self._fail(exc, t)
        self._mode = _CONTINUOUS
        self._changed = False
        self._forget()
        return x

    @property
    def terminated(self) -> bool:
        """True once the FMU asked to terminate the simulation."""
        return self._mode == _TERMINATED

    # -- initial state -----------------------------------------------------

    def initial_state(self, values: Mapping[str, float] | None = None
                      ) -> npt.NDArray[np.float64]:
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

    def set_initial_state(self, values: Mapping[str, float]) -> None:
        """Set entries of the default initial state from
        ``{state name: value}``."""
        for i, v in self._state_items(values, "set_initial_state"):
            self._x0[i] = v

    # -- exact Jacobians ---------------------------------------------------

    @property
    def provides_directional_derivative(self) -> bool:
        """Whether `jacobians` can use the FMU's directional derivatives:
        an FMI 2.0 FMU that declares ``providesDirectionalDerivative``, with
        continuous real inputs and outputs only."""
        return bool(not self._fmi3
                    and self.model_description.modelExchange
                    .providesDirectionalDerivative
                    and not self.discrete_inputs
                    and not self.discrete_outputs)

    def jacobians(self, t: float, x: npt.ArrayLike, u: npt.ArrayLike
                  ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64],
                             npt.NDArray[np.float64],
                             npt.NDArray[np.float64]] | None:
        """Exact Jacobians from ``fmi2GetDirectionalDerivative``.

        Returns
        -------
        (A, B, C, D) or None
            ``A = df/dx`` (nstates, nstates), ``B = df/du`` (nstates,
            ninputs), ``C = dh/dx`` (noutputs, nstates), ``D = dh/du``
            (noutputs, ninputs) at ``(t, x, u)``; None if the FMU does not
            provide directional derivatives
            (`provides_directional_derivative`).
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

    def copy(self, name: str | None = None,
             use_prefix_suffix: bool = True) -> "FMUPlant":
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
        events = ""
        if self.has_events:
            events = (f", events ({self.n_event_indicators} indicators, "
                      f"{len(self.discrete_inputs)} discrete inputs)")
        return (f"<FMUPlant {self.name!r} of {self.path.name}: "
                f"{self.nstates} states, {self.ninputs} inputs, "
                f"{self.noutputs} outputs{events}, {state}>")

    # -- private -----------------------------------------------------------

    def _buffers(self, md, inputs, outputs):
        """ctypes buffers and their numpy views, built once."""
        self._nx, self._nu, self._ny = (len(self.state_vrs),
                                        len(self.input_vrs),
                                        len(self.output_vrs))
        self._nz = self.n_event_indicators
        real64 = "Float64" if self._fmi3 else "Real"
        vr_type = c_uint
        # continuous inputs: one group of 64-bit reals set as a whole (the
        # common case, and today's fast path), else typed groups
        cont = [i for i in range(self._nu) if i not in self.discrete_inputs]
        self._u_simple = (len(cont) == self._nu
                          and all(v.type == real64 for v in inputs))
        self._vr_u = (vr_type * self._nu)(*self.input_vrs)
        self._u_buf = (c_double * self._nu)()
        self._uv = np.ctypeslib.as_array(self._u_buf) if self._nu \
            else np.zeros(0)
        self._uc_groups = [] if self._u_simple else signal_groups(
            md, inputs, cont, False)
        self._ud_groups = signal_groups(md, inputs, self.discrete_inputs,
                                        False)
        self._y_simple = all(v.type == real64 for v in outputs)
        self._vr_y = (vr_type * self._ny)(*self.output_vrs)
        self._y_buf = (c_double * self._ny)()
        if self._y_simple and self._ny:
            self._y = np.ctypeslib.as_array(self._y_buf)
        else:
            self._y = np.zeros(self._ny)
        self._y_groups = [] if self._y_simple else signal_groups(
            md, outputs, range(self._ny), True)
        self._x_buf = (c_double * self._nx)()
        self._dx_buf = (c_double * self._nx)()
        self._z_buf = (c_double * self._nz)()
        self._xv = np.ctypeslib.as_array(self._x_buf) if self._nx \
            else np.zeros(0)
        self._dx = np.ctypeslib.as_array(self._dx_buf) if self._nx \
            else np.zeros(0)
        self._z = np.ctypeslib.as_array(self._z_buf) if self._nz \
            else np.zeros(0)
        self._forget()

    def _forget(self):
        """Forget what the instance holds: the next call sets everything."""
        self._t = None
        self._xb = self._ub = None
        self._dx_ok = self._y_ok = self._z_ok = False

    def _bind(self):
        fmu = self._fmu = self._inst.fmu
        self._c = fmu.component
        k = 1 if self._fmi3 else 0
        for ours, names in _CALLS.items():
            setattr(self, "_" + ours, getattr(fmu, names[k]))
        if self._fmi3:
            set64, get64 = fmu.fmi3SetFloat64, fmu.fmi3GetFloat64
            self._set_real = lambda c, vr, n, buf: set64(c, vr, n, buf, n)
            self._get_real = lambda c, vr, n, buf: get64(c, vr, n, buf, n)
            self._new_discrete = fmu.updateDiscreteStates
        else:
            self._set_real = fmu.fmi2SetReal
            self._get_real = fmu.fmi2GetReal
            self._new_discrete = fmu.newDiscreteStates
        for g in self._uc_groups + self._ud_groups + self._y_groups:
            g.bind(fmu)

    def _unbind(self):
        self._forget()
        self._fmu = self._c = None
        for ours in _CALLS:
            setattr(self, "_" + ours, None)
        self._set_real = self._get_real = self._new_discrete = None
        for g in self._uc_groups + self._ud_groups + self._y_groups:
            g.bind(None)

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

    def _require(self, mode, what, t):
        """Refuse an event-protocol call out of sequence."""
        self._check_open(what)
        if self._mode == mode:
            return
        if self._mode == _TERMINATED:
            raise SimulationError(
                f"FMU block '{self.name}' ({self.path.name}): the FMU asked "
                f"to terminate the simulation; cannot {what} at t = "
                f"{float(t):.6g} s. Stop the run there, or open a new "
                f"{self._reopen}.", time=float(t))
        expected = ("after leave_event_mode (in continuous-time mode)"
                    if mode == _CONTINUOUS else
                    "between enter_event_mode and leave_event_mode")
        raise SimulationError(
            f"FMU block '{self.name}' ({self.path.name}): {what} called at "
            f"t = {float(t):.6g} s while the block is in {self._mode} mode; "
            f"the event protocol (masndo.events) calls it {expected}.",
            time=float(t))

    def _write_inputs(self, u):
        """Set the continuous inputs from `u` (if they differ)."""
        ub = u.tobytes()
        if ub == self._ub:
            return
        self._ub = None
        self._dx_ok = self._y_ok = self._z_ok = False
        if self._nu:
            if self._u_simple:
                self._uv[:] = u
                self._set_real(self._c, self._vr_u, self._nu, self._u_buf)
            else:
                for g in self._uc_groups:
                    g.store(u)
                    g.call(self._c)
        self._ub = ub

    def _load(self, t, x, u):
        """Make the instance hold ``(t, x, u)``, setting only what differs
        (in event mode: the continuous inputs only)."""
        if self._inst.fmu is None:
            self._check_open("evaluate")
        try:
            if self._mode != _CONTINUOUS:
                self._write_inputs(u)
                self._dx_ok = self._y_ok = self._z_ok = False
                return
            if t != self._t:
                self._t = None
                self._dx_ok = self._y_ok = self._z_ok = False
                self._set_time(self._c, t)
                self._t = t
                if t != self._t0:
                    self._ran = True
            xb = x.tobytes()
            if xb != self._xb:
                self._xb = None
                self._dx_ok = self._y_ok = self._z_ok = False
                if self._nx:
                    self._xv[:] = x
                    self._set_states(self._c, self._x_buf, self._nx)
                self._xb = xb
            self._write_inputs(u)
        except FMICallException as exc:
            self._fail(exc, t)

    def _initialize(self):
        """Start values, initialization at the start time and its event
        iteration, continuous-time mode; the continuous states there."""
        fmu, start, t0 = self._inst.fmu, self._start, self._t0
        if self._fmi3:
            _apply_start_values(fmu, start)
            fmu.enterInitializationMode(startTime=t0)
        else:
            fmu.setupExperiment(startTime=t0)
            _apply_start_values(fmu, start)
            fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        for _ in range(MAX_EVENT_ITERATIONS):
            (needed, terminate, _nominals, _changed, defined,
             when) = self._new_discrete()
            if terminate:
                raise FMUError(f"FMU file '{self.path}': the FMU asked to "
                               f"terminate during initialization. Check its "
                               f"start values and parameters.")
            if not needed:
                break
        else:
            raise FMUError(f"FMU file '{self.path}': the event iteration at "
                           f"initialization did not settle in "
                           f"MAX_EVENT_ITERATIONS = {MAX_EVENT_ITERATIONS} "
                           f"iterations: its discrete equations have no "
                           f"fixed point at the start values; check them.")
        self._next_time = float(when) if defined else math.inf
        fmu.enterContinuousTimeMode()
        x0 = (c_double * self._nx)()
        if self._nx:
            self._get_states(self._c, x0, self._nx)
        return np.array(x0[:], dtype=float)

    def _fail(self, exc, t, release=False):
        """Turn fmpy's FMICallException into FMICallError; release the
        instance first on an error or fatal status (or if `release`)."""
        status = (status_name3 if self._fmi3 else status_name)(exc.status)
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
               "the instance is still usable: FMI lets an FMU decline "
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
    """A Model Exchange instance (FMI 2.0 or 3.0); ``error`` is the
    FMICallError that released it, if any."""

    fmu_class = FMU2Model
    fmu_class3 = FMU3Model
    interface = "modelExchange"

    def __init__(self, folder, debug_logging=False):
        super().__init__(folder, debug_logging)
        self.error = None


def _continuous_real(v):
    """A real variable of variability continuous (set at any evaluation)."""
    return v.type in REAL_TYPES and v.variability in (None, "continuous")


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
