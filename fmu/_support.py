"""What the FMU blocks share: FMI callbacks, per-instance log books, start
values.

`FMUPlant` (Model Exchange) and `FMUSlave` (Co-Simulation) both use one
process-wide logger router (fmpy's C logger proxy forwards every FMI 2.0
FMU's variadic messages to a single Python function; FMI 3.0 instances log
through `masndo.fmu._fmi3.LOG_MESSAGE` into the same per-instance books),
the memory callbacks, the checking and setting of user start values
(FMI 2.0 and 3.0 types), the variables that can be signals
(`signal_variables`), and the typed groups of inputs and outputs
(`SignalGroup`) with the one check of the values fed to integer and
Boolean inputs (`input_problems`).
"""

import math
import os
import weakref
from pathlib import Path
from typing import TYPE_CHECKING, Any
from collections import deque
from ctypes import byref, c_uint, sizeof

import numpy as np
from fmpy import calloc, free
from fmpy.fmi1 import FMICallException, printLogMessage
from fmpy.logging import addLoggerProxy
from fmpy.fmi2 import (
    fmi2CallbackFunctions, fmi2Fatal, fmi2CallbackLoggerTYPE, fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE, fmi2ValueReference, fmi2Real, fmi2Integer,
    fmi2Boolean, fmi2String)

from fmpy.fmi3 import _FMU3, fmi3ValueReference, fmi3String

from masndo.errors import FMICallError, FMUError
from masndo.fmu.archive import remove_folder
from masndo.fmu._fmi3 import (
    REAL_TYPES, TYPES, instantiate_co_simulation, instantiate_model_exchange,
    is_fmi3, type_info, unsupported_variable)

#: Names of the FMI 2.0 status codes, by value.
STATUS_NAMES = ("fmi2OK", "fmi2Warning", "fmi2Discard", "fmi2Error",
                "fmi2Fatal", "fmi2Pending")

_LOG_LIMIT = 1000          # messages kept per instance (the newest)


def status_name(status):
    """The name of an FMI 2.0 status code."""
    return (STATUS_NAMES[status] if 0 <= status < len(STATUS_NAMES)
            else f"illegal status {status}")


class FMUBlockLifecycle:
    """Closing, context management and copying, shared by `FMUPlant` and
    `FMUSlave`.

    Contract: the block has ``path``, ``name``, ``_inst`` (with ``fmu``,
    ``folder``, ``book``, ``closed_by_user`` and ``release()`` returning the
    FMI exception of the terminate call or None), ``_finalizer``,
    ``_unbind()``, ``copy(name)``, and defines ``_failed`` (True once an FMI
    error released the instance), ``_reopen`` (the call that opens the FMU
    again, for messages) and ``_time_now`` (the FMU's time).
    """

    if TYPE_CHECKING:          # the contract above, for the type checker
        path: Path
        name: str
        _inst: Any
        _finalizer: Any
        _failed: bool

        @property
        def _reopen(self) -> str: ...

        @property
        def _time_now(self) -> float | None: ...

        def _unbind(self) -> None: ...

    @property
    def closed(self) -> bool:
        """True once the instance and folder are released."""
        return self._inst.fmu is None

    @property
    def unzipdir(self) -> str | None:
        """The unzip folder (None once released)."""
        return self._inst.folder

    @property
    def log(self) -> list[str]:
        """The FMU's log messages, oldest first (the newest 1000)."""
        return list(self._inst.book.messages)

    def close(self) -> None:
        """Terminate, free the instance and remove the unzip folder.

        Raises
        ------
        FMUError
            If the block was already closed by `close`.  (After an FMI error
            released it, `close` does nothing.)
        FMICallError
            If ``fmi2Terminate`` fails (the instance is freed and the folder
            removed all the same).
        """
        if self._failed:                     # released after an FMI error
            return
        if self._inst.closed_by_user:
            raise FMUError(f"FMU block '{self.name}' ({self.path.name}) is "
                           f"already closed; close() releases a block once. "
                           f"Open a new {self._reopen} to use the FMU again.")
        self._inst.closed_by_user = True
        time = self._time_now
        self._finalizer.detach()
        exc = self._inst.release()
        self._unbind()
        if exc is not None:
            status = status_name(exc.status)
            raise FMICallError(
                exc.function, status, time, self.log,
                message=f"FMU block '{self.name}' ({self.path.name}): "
                        f"{exc.function} returned {status} while closing; "
                        f"the instance was freed and its folder removed "
                        f"all the same.") from exc

    def __enter__(self):
        return self

    def __exit__(self, *exc_info):
        if not (self._inst.closed_by_user or self._failed):
            self.close()
        return False

    def __copy__(self):
        return self.copy(self.name)

    def __deepcopy__(self, memo):
        return self.copy(self.name)

    def __reduce__(self):
        kind = type(self).__name__
        raise FMUError(f"FMU block '{self.name}' cannot be pickled: it owns "
                       f"a loaded FMU instance. Send the FMU path and open "
                       f"an {kind} in the other process.")


class _LogBook:
    """One instance's log messages; its `key` is the FMI
    ``componentEnvironment`` that routes the FMU's messages here."""

    __slots__ = ("messages", "key", "__weakref__")

    def __init__(self):
        self.messages = deque(maxlen=_LOG_LIMIT)
        self.key = id(self)
        _BOOKS[self.key] = self


# fmpy formats the FMU's variadic log messages in a small C proxy
# (fmpy.logging.addLoggerProxy) that forwards them to ONE process-wide Python
# logger.  Every FMUPlant therefore installs the same router, which finds the
# instance's log book by the componentEnvironment pointer; messages of other
# fmpy instances (no book) are printed as fmpy does by default.  The registry
# holds weak references only: a book lives as long as its block's instance.
_BOOKS: weakref.WeakValueDictionary[int, _LogBook] = \
    weakref.WeakValueDictionary()


def _route(env, instance_name, status, category, message):
    book = _BOOKS.get(env) if env else None
    if book is None:
        printLogMessage(env, instance_name, status, category, message)
        return
    label = status_name(status)
    book.messages.append(
        f"[{label}] {_text(category)}: {_text(message)}")


def _text(b):
    return b.decode("utf-8", "replace") if b else ""


_ROUTE = fmi2CallbackLoggerTYPE(_route)
_CALLOC = fmi2CallbackAllocateMemoryTYPE(calloc)
_FREE = fmi2CallbackFreeMemoryTYPE(free)


def _start_value_plan(md, values, path):
    """``[(type, vr, value)]`` for `start_values`, every problem at once."""
    by_name = {v.name: v for v in md.modelVariables}
    plan, problems = [], []
    for name, value in values.items():
        v = by_name.get(name)
        if v is None:
            problems.append(f"{name!r} is not a variable of the FMU")
            continue
        settable = (v.causality in ("parameter", "input")
                    or v.initial in ("exact", "approx"))
        if not settable or v.variability == "constant":
            problems.append(f"{name!r} (causality {v.causality}, "
                            f"variability {v.variability}) has no start "
                            f"value that can be set")
            continue
        why = unsupported_variable(md, v) if v.type != "String" else None
        if why is not None:
            problems.append(f"{name!r} {why}")
            continue
        kind = _KIND.get(v.type)
        try:
            value = {"Real": float, "Integer": int, "Boolean": bool,
                     "String": str}[kind](value)
        except (KeyError, TypeError, ValueError):
            problems.append(f"{name!r} is a {v.type} variable; {value!r} "
                            f"does not convert")
            continue
        if kind == "Integer" and v.type in _INT_RANGES:
            lo, hi = _INT_RANGES[v.type]
            if not lo <= value <= hi:
                problems.append(f"{name!r} is an {v.type} variable; "
                                f"{value} is out of its range [{lo}, {hi}]")
                continue
        plan.append((v.type if is_fmi3(md) else kind, v.valueReference,
                     value))
    if problems:
        names = sorted(v.name for v in md.modelVariables
                       if v.causality in ("parameter", "input")
                       or v.initial in ("exact", "approx"))
        raise FMUError(problems, header=(
            f"`start_values` for FMU file '{path}' (the variables that take "
            f"start values are {names}):"))
    return plan


def _apply_start_values(fmu, plan):
    """Set the start values of `plan` (`_start_value_plan`) on `fmu`, an
    fmpy FMI 2.0 or 3.0 object with a live component."""
    if isinstance(fmu, _FMU3):
        for kind, vr, value in plan:
            if kind == "String":
                fmu.fmi3SetString(fmu.component,
                                  (fmi3ValueReference * 1)(vr), 1,
                                  (fmi3String * 1)(value.encode("utf-8")), 1)
                continue
            info = TYPES[kind]
            getattr(fmu, info.setter)(fmu.component,
                                      (fmi3ValueReference * 1)(vr), 1,
                                      (info.ctype * 1)(value), 1)
        return
    setters = {"Real": (fmu.fmi2SetReal, fmi2Real),
               "Integer": (fmu.fmi2SetInteger, fmi2Integer),
               "Boolean": (fmu.fmi2SetBoolean, fmi2Boolean),
               "String": (fmu.fmi2SetString, fmi2String)}
    for kind, vr, value in plan:
        setter, ctype = setters[kind]
        if kind == "String":
            value = value.encode("utf-8")
        setter(fmu.component, (fmi2ValueReference * 1)(vr), 1,
               (ctype * 1)(value))


#: The converter family of each FMI type, for start values.
_KIND = {"Real": "Real", "Integer": "Integer", "Enumeration": "Integer",
         "Boolean": "Boolean", "String": "String", "Float64": "Real",
         "Float32": "Real", "Int8": "Integer", "UInt8": "Integer",
         "Int16": "Integer", "UInt16": "Integer", "Int32": "Integer",
         "UInt32": "Integer", "Int64": "Integer", "UInt64": "Integer"}

_INT_RANGES = {f"{s}Int{n}": ((0, 2 ** n - 1) if s else
                              (-2 ** (n - 1), 2 ** (n - 1) - 1))
               for s in ("", "U") for n in (8, 16, 32, 64)}
_INT_RANGES["Integer"] = (-2 ** 31, 2 ** 31 - 1)


def _vector(a):
    a = np.asarray(a, dtype=float)
    return a.reshape(-1) if a.ndim != 1 else a


#: The open instances of FMUs that can be instantiated only once per
#: process, by ``(interface, GUID)``: the instance name.
_ONCE_PER_PROCESS: dict[tuple[str | None, str], str] = {}


class FMUInstance:
    """What an FMU block owns: the fmpy FMU object, the unzip folder, the
    log book.  Kept apart from the block so that the block's
    `weakref.finalize` safety net can release it without holding a
    reference to the block.

    Subclasses set ``fmu_class`` (``FMU2Model`` or ``FMU2Slave``),
    ``fmu_class3`` (``FMU3Model`` or ``FMU3Slave``, for FMI 3.0 FMUs) and
    ``interface`` (the model description's attribute, ``"modelExchange"``
    or ``"coSimulation"``), and may extend `_before_free`.  ``fmi3`` is
    True once an FMI 3.0 FMU is loaded; FMI 3.0 instances log through
    `masndo.fmu._fmi3.LOG_MESSAGE` into the same book.
    """

    fmu_class = None
    fmu_class3 = None
    interface: str | None = None
    fmi3 = False

    def __init__(self, folder, debug_logging=False):
        self.folder = folder
        self.fmu = None
        self.book = _LogBook()
        self.closed_by_user = False
        self.debug_logging = debug_logging
        self._callbacks = None

    def load(self, md, instance_name, path):
        """Load the binary and instantiate it with a per-instance logger.

        An FMU that declares ``canBeInstantiatedOnlyOncePerProcess`` for
        this interface is refused while another instance of it (the same
        GUID) is open in this process: masndo opens one instance per agent
        and per copy, which such an FMU does not allow."""
        once = bool(getattr(getattr(md, self.interface, None),
                            "canBeInstantiatedOnlyOncePerProcess", False))
        if once:
            key = (self.interface, md.guid)
            if key in _ONCE_PER_PROCESS:
                raise FMUError(
                    f"FMU file '{path}' declares "
                    f"canBeInstantiatedOnlyOncePerProcess=\"true\" and an "
                    f"instance of it ({_ONCE_PER_PROCESS[key]!r}) is already "
                    f"open in this process, while masndo opens one "
                    f"instance per agent (and per copy of a block); use this "
                    f"FMU for one agent only (and close the block before "
                    f"opening it again), or export it without that "
                    f"restriction")
            _ONCE_PER_PROCESS[key] = str(instance_name)
            self._once = key
        try:
            self._load(md, instance_name, path)
        except BaseException:
            self._forget_once()
            raise

    def _forget_once(self):
        key = getattr(self, "_once", None)
        if key is not None:
            _ONCE_PER_PROCESS.pop(key, None)
            self._once = None

    def _load(self, md, instance_name, path):
        cwd = os.getcwd()
        self.fmi3 = is_fmi3(md)
        cls = self.fmu_class3 if self.fmi3 else self.fmu_class
        if cls is None:
            raise FMUError(f"FMU file '{path}': FMI {md.fmiVersion} "
                           f"{self.interface} FMUs are not supported by "
                           f"this block. Export the model as an FMI 2.0 "
                           f"FMU.")
        try:
            fmu = cls(
                guid=md.guid,
                modelIdentifier=getattr(md, self.interface).modelIdentifier,
                unzipDirectory=str(self.folder),
                instanceName=str(instance_name))
        except Exception as exc:
            raise FMUError(f"FMU file '{path}': its binary for this platform "
                           f"could not be loaded ({exc}). Check that it was "
                           f"built for this machine and that the libraries "
                           f"it needs are installed (`ldd` on the .so).") \
                from exc
        finally:
            # fmpy changes into the binary's folder to load it and does not
            # change back when loading fails: restore the working directory
            # before the folder is removed.
            os.chdir(cwd)
        self.fmu = fmu
        if self.fmi3:
            self.instantiate(path)
            return
        cb = fmi2CallbackFunctions()
        cb.logger = _ROUTE
        cb.allocateMemory = _CALLOC
        cb.freeMemory = _FREE
        cb.componentEnvironment = self.book.key
        addLoggerProxy(byref(cb))
        self._callbacks = cb
        self.instantiate(path)

    def instantiate(self, path):
        """``fmi2Instantiate`` (again) with the same callbacks (FMI 3.0:
        ``fmi3InstantiateModelExchange`` or ``fmi3InstantiateCoSimulation``
        with the same log book)."""
        try:
            if not self.fmi3:
                self.fmu.instantiate(callbacks=self._callbacks,
                                     loggingOn=self.debug_logging)
            elif self.interface == "modelExchange":
                instantiate_model_exchange(self.fmu, self.book.key,
                                           self.debug_logging)
            else:
                instantiate_co_simulation(self.fmu, self.book.key,
                                          self.debug_logging)
        except Exception as exc:
            name = ("fmi2Instantiate" if not self.fmi3 else
                    "fmi3InstantiateModelExchange"
                    if self.interface == "modelExchange" else
                    "fmi3InstantiateCoSimulation")
            raise FMUError(
                f"FMU file '{path}': {name} failed ({exc})"
                + ("; the FMU logged:\n  " + "\n  ".join(self.book.messages)
                   if self.book.messages else "")
                + ". Check the FMU's GUID and resources.") from exc

    def _before_free(self, fmu, after):
        """Called with a live component before terminate/free."""

    def release(self, after=None):
        """Terminate (if `after` is None), free, unload, remove the folder.

        `after` is the status (``fmi2Error``, ``fmi2Fatal``) that caused the
        release, if any.  Returns the FMICallException of a failed
        ``fmi2Terminate``, else None.  Safe to call more than once.
        """
        fmu, self.fmu = self.fmu, None
        failure = None
        try:
            if fmu is not None and fmu.component is not None:
                self._before_free(fmu, after)
                if after is None:
                    try:
                        fmu.terminate()
                    except FMICallException as exc:
                        failure = exc
                if after == fmi2Fatal or (failure is not None
                                          and failure.status == fmi2Fatal):
                    fmu.freeLibrary()       # FMI 2.0: no call after fatal
                else:
                    fmu.freeInstance()      # fmi2FreeInstance + unload
            elif fmu is not None:
                fmu.freeLibrary()
        finally:
            self._forget_once()
            remove_folder(self.folder)
            self.folder = None
        return failure


# -- signals: which variables, typed groups, the integer/Boolean check -------

def signal_variables(md, path, block):
    """The states, inputs and outputs of an FMU block, in their orders.

    `block` is ``'FMUPlant'`` (Model Exchange: states from the
    ``Derivatives`` list; a ``Clock`` of any causality is refused, as
    clocked partitions are not supported) or ``'FMUSlave'``
    (Co-Simulation: no states, ``[]``; clocked inputs and outputs are
    refused).  Raises `FMUError` listing every variable the block cannot
    exchange (`masndo.fmu._fmi3.unsupported_variable`), before anything is
    extracted.
    """
    problems, states = [], []
    if block == "FMUPlant":
        for d in md.derivatives:
            s = d.variable.derivative
            for v, role in ((s, "state"), (d.variable, "derivative")):
                if v is not None and getattr(v, "dimensions", None):
                    problems.append(f"{role} '{v.name}' "
                                    f"{unsupported_variable(md, v)}")
            states.append(s)
    inputs, outputs = [], []
    for v in md.modelVariables:
        if (block == "FMUPlant" and v.type == "Clock"
                and v.causality not in ("input", "output")):
            problems.append(f"{v.causality} '{v.name}' "
                            f"{unsupported_variable(md, v)}")
            continue
        if v.causality not in ("input", "output"):
            continue
        why = unsupported_variable(md, v)
        if why is not None:
            problems.append(f"{v.causality} '{v.name}' {why}")
        elif v.causality == "input":
            inputs.append(v)
        else:
            outputs.append(v)
    if problems:
        kind = "Model Exchange" if block == "FMUPlant" else "Co-Simulation"
        what = ("inputs, outputs and states" if block == "FMUPlant" else
                "inputs and outputs")
        raise FMUError(problems + [
            f"only scalar Real/Float, integer, Enumeration and Boolean "
            f"{what} can be signals of an {block}; export the model "
            f"without these (or with them as parameters or locals)"],
            header=f"FMU file '{path}': cannot be used as an {block} (FMI "
                   f"{md.fmiVersion} {kind}): {len(problems)} "
                   f"variable(s) cannot be exchanged:")
    return states, inputs, outputs


class SignalGroup:
    """Inputs or outputs of one FMI type: value references, a ctypes
    buffer with its numpy view, their positions ``idx`` in the signal
    vector, their names, and the bound setter (inputs) or getter
    (outputs), `call`."""

    def __init__(self, md, variables, idx, get):
        info = type_info(md, variables[0])
        self.type = variables[0].type
        self.names = [v.name for v in variables]
        self.idx = np.asarray(idx, dtype=np.intp)
        n = self.n = len(variables)
        self.vr = (c_uint * n)(*(v.valueReference for v in variables))
        self.buf = (info.ctype * n)()
        self.view = np.ctypeslib.as_array(self.buf)
        self.real = self.type in REAL_TYPES
        self.boolean = self.type == "Boolean"
        self.lo = self.hi = None
        if not (self.real or self.boolean):
            bits = 8 * sizeof(info.ctype)
            signed = info.ctype(-1).value == -1
            self.lo = -2 ** (bits - 1) if signed else 0
            self.hi = 2 ** (bits - 1) - 1 if signed else 2 ** bits - 1
        self._fname = info.getter if get else info.setter
        self._fmi3 = is_fmi3(md)
        self.call = None

    def bind(self, fmu):
        """Bind `call(component)` to `fmu`'s setter or getter (None:
        unbind)."""
        if fmu is None:
            self.call = None
            return
        f, vr, n, buf = getattr(fmu, self._fname), self.vr, self.n, self.buf
        if self._fmi3:
            def call(c):
                f(c, vr, n, buf, n)
        else:
            def call(c):
                f(c, vr, n, buf)
        self.call = call

    def store(self, u):
        """Copy this group's entries of the signal vector `u` into the
        buffer (checked by `input_problems` first)."""
        vals = u[self.idx]
        if self.boolean:
            self.view[:] = vals != 0.0
        elif self.real:
            self.view[:] = vals
        else:
            self.view[:] = [int(v) for v in vals]

    def read_into(self, c, y):
        """Call the getter on component `c` and put the values into `y`
        (floats; a Boolean 1.0 or 0.0)."""
        self.call(c)
        y[self.idx] = (self.view != 0) if self.boolean else self.view

    def problems(self, u):
        """Why entries of `u` do not fit this group's type (list of str,
        one per input)."""
        if self.real:
            return []
        out = []
        for j, i in enumerate(self.idx):
            v = float(u[i])
            if self.boolean:
                if v not in (0.0, 1.0):
                    out.append(f"input '{self.names[j]}' (Boolean) is "
                               f"{v!r}, not 0.0 or 1.0")
            elif not (math.isfinite(v) and v == int(v)
                      and self.lo <= int(v) <= self.hi):
                out.append(f"input '{self.names[j]}' ({self.type}) is "
                           f"{v!r}, not a whole number in [{self.lo}, "
                           f"{self.hi}]")
        return out


def signal_groups(md, variables, idx, get):
    """`SignalGroup` of the variables ``variables[i]`` for ``i`` in `idx`,
    one per FMI type in order of first appearance."""
    by_type = {}
    for i in idx:
        by_type.setdefault(variables[i].type, []).append(i)
    return [SignalGroup(md, [variables[i] for i in ix], ix, get)
            for ix in by_type.values()]


def input_problems(groups, u, where):
    """Refuse values of `u` that the integer and Boolean inputs of
    `groups` cannot take: `FMUError` listing every such input, headed by
    `where` (the block and the time), or nothing."""
    problems = []
    for g in groups:
        problems += g.problems(u)
    if problems:
        raise FMUError(problems + [
            "nothing is rounded: feed integer inputs whole numbers and "
            "Boolean inputs 0.0 (false) or 1.0 (true), e.g. np.round(...) "
            "or a comparison, in the block that drives them"],
            header=f"{where}: inputs that their FMI types cannot hold:")
