"""Export an agent model as an FMI 2.0 FMU (Model Exchange and Co-Simulation).

`export_fmu` generates C99 from the model's one symbolic definition
(`masndo.fmu.codegen`), adds the generic runtime of ``masndo/fmu/c``,
compiles both with the system C compiler into
``binaries/<platform>/<modelIdentifier>.so`` and zips them with
``modelDescription.xml``, ``sources/`` (to rebuild elsewhere) and
``documentation/_main.html``.

Variables (named like the signals of `masndo.blocks.plant_block`, naming
convention ``flat``), in value-reference order:

=================  ===========  ============  ==========  =====================
name               causality    variability   initial     start
=================  ===========  ============  ==========  =====================
``u[k]``           input        continuous    (none)      0
``dq[l]``          input        continuous    (none)      0
``xq[l]``          output       continuous    exact       0, settable
``der(xq[l])``     local        continuous    calculated  (derivative of xq[l])
``Dq[l]``          output       continuous    calculated  ``DeltaF^q + d^q``
model parameters   parameter    fixed         exact       the export's values
``cs_step``        parameter    fixed         exact       the RK4 sub-step (s)
=================  ===========  ============  ==========  =====================

Each state is itself the output variable ``xq[l]`` (``der(xq[l])`` points to
it with ``derivative=``), rather than a local state plus an output alias:
FMI 2.0 aliases share the value reference but need distinct names, so an
alias could not carry the native name ``xq[l]``; and FMI 2.0 allows a
continuous state to have causality output.  This is what `fmpy.validate_fmu`
accepts.  The initial state is the start value of ``xq[l]``
(``initial="exact"``): set it with `fmi2SetReal` before
`fmi2ExitInitializationMode` (fmpy: ``start_values={"x1[0]": 0.5}``).
Parameters have variability fixed: set them the same way, before the end of
initialization.

A model with events (``model.has_events``: ``sign``, ``Abs``, ``Min``,
``Max`` or ``Piecewise`` in ``DeltaF``, see `masndo.models.events`) gives an
FMU with ``numberOfEventIndicators`` = its number of indicators ``z_k(x;
p)``, evaluated in its hybrid form: the right-hand side is smooth given one
mode per indicator, ``mode_k = sign(z_k)`` (the mode rule of
`masndo.models.events`), set at ``fmi2ExitInitializationMode`` from the
initial state and at every event from the current state.  Model Exchange:
``fmi2GetEventIndicators`` returns the indicators with the hysteresis
rule of `masndo.models.events.reported_indicators` (``mode z + eps`` where
the mode is not 0, ``|z| - eps`` where it is, ``eps =
EVENT_HYSTERESIS``: an event happens when ``z`` has moved ``eps`` past
zero in either direction, so the mode rule sees it on its new side even
where an importer's root finder stops exactly on a zero),
``fmi2NewDiscreteStates`` sets
the modes (``newDiscreteStatesNeeded`` false, no time events, the
continuous states unchanged).  Co-Simulation: ``fmi2DoStep`` checks the
indicators after every RK4 sub-step; a sign change is located by bisection
of the sub-step (re-stepping from its start) to ``EVENT_TIME_TOL``, the
modes are switched there and the sub-step is completed.  The modes are part
of the FMU state (``fmi2GetFMUstate``).  A model without events gives the
same ``model.c``, ``modelDescription.xml`` (but for the GUID, which tracks
the runtime) and results as before events existed.
"""

from __future__ import annotations

import hashlib
import html
import os
import shutil
import subprocess
import tempfile
import uuid
import xml.etree.ElementTree as ET
import zipfile
from collections.abc import Mapping
from importlib import resources
from typing import TYPE_CHECKING

import numpy as np

from masndo.errors import FMUError, ModelError
from masndo.fmu import codegen
from masndo.events import CHATTER_EVENTS, CHATTER_GAP
from masndo.models.events import EVENT_HYSTERESIS
from masndo.outputs import (OutputDirectoryError, atomic_file,
                              check_writable)

if TYPE_CHECKING:                                   # pragma: no cover
    from masndo.models.base import StrictFeedbackModel

__all__ = ["export_fmu", "model_description_xml", "fmu_variables",
           "DEFAULT_CS_STEP", "RUNTIME_FILES", "EVENT_TIME_TOL"]

#: Default Co-Simulation RK4 sub-step (s).  RK4's global error is O(h^4):
#: at 1e-3 s it is at most 4e-9 over 2 s for the shipped models (the arm,
#: whose armature time constant La/Ra is 0.1 s, is the worst).
DEFAULT_CS_STEP = 1e-3

#: Co-Simulation with events: the width (s) to which bisection locates a
#: sign change of an event indicator inside an RK4 sub-step (the C
#: runtime's ``EVENT_TIME_TOL``).
EVENT_TIME_TOL = 1e-12



#: The generic runtime (package data of masndo.fmu), copied to ``sources/``.
RUNTIME_FILES = ("masndo_fmu.c", "masndo_model.h", "fmi2Functions.h",
                 "fmi2FunctionTypes.h", "fmi2TypesPlatform.h")

#: The files compiled (in this order), as listed in <SourceFiles>.
SOURCE_FILES = ("model.c", "masndo_fmu.c")

_CFLAGS = ("-std=c99", "-O2", "-fPIC", "-shared")
_FIXED_ZIP_TIME = (2000, 1, 1, 0, 0, 0)      # reproducible archives


def export_fmu(model: StrictFeedbackModel | type[StrictFeedbackModel] | str,
               path: str | os.PathLike[str],
               params: Mapping[str, float] | None = None,
               cs_step: float = DEFAULT_CS_STEP, *,
               cc: str | None = None,
               options: Mapping[str, str] | None = None) -> str:
    """Export `model` as an FMI 2.0 FMU (Model Exchange and Co-Simulation).

    The C code is generated from the model's symbolic definition and
    compiled; the FMU passes ``fmpy.validate_fmu`` (module docstring:
    variables, events).

    Parameters
    ----------
    model : StrictFeedbackModel, its class, or str
        The model, or the name of a shipped model (``masndo models``).
    path : str or os.PathLike
        The ``.fmu`` file to write; its directory must exist.  The file is
        written to a temporary name and renamed at the end, so a failed
        export leaves no file behind (and an existing file untouched).
    params : dict, optional
        Parameter values (name -> float), the start values of the FMU's
        parameters; defaults to the model's.
    cs_step : float
        Default of the Co-Simulation RK4 sub-step parameter ``cs_step`` (s).
    cc : str, optional
        The C compiler (default: ``$CC``, else ``gcc``).
    options : dict, optional
        What the messages call ``model``, ``path``, ``params`` and
        ``cs_step``, and how their examples are written: the command
        line passes its options (``{"path": "--out", "cs_step":
        "--cs-step", ...}``); the Python names by default.

    Returns
    -------
    str
        The absolute path of the FMU.

    Raises
    ------
    FMUError
        Unknown model, bad parameters or ``cs_step``, a bad ``path``, no
        compiler, or a compiler that fails (its stderr is in the message);
        a model whose discontinuities cannot be turned into events
        (`masndo.models.events.hybrid_form`'s problems, all of them).

    Examples
    --------
    >>> import os
    >>> from masndo.fmu import check_fmu, export_fmu
    >>> path = export_fmu("paper", "paper.fmu", params={"c": 0.5})
    >>> os.path.basename(path)
    'paper.fmu'
    >>> md = check_fmu(path)
    >>> [(v.name, v.start) for v in md.modelVariables
    ...  if v.causality == "parameter"]
    [('c', '0.5'), ('cs_step', '0.001')]
    >>> export_fmu("paper", "paper.zip")
    Traceback (most recent call last):
    ...
    masndo.errors.FMUError: `path` '.../paper.zip' must end in .fmu (FMI
    requires the extension); e.g. export_fmu('paper', 'paper.fmu')
    """
    names = _names(options)
    spec = _Spec(model, params, cs_step, names)
    path = os.path.abspath(os.fspath(path))
    if not path.lower().endswith(".fmu"):
        example = f"{names['path']} {spec.model.name}.fmu" if \
            names["cli"] else (f"export_fmu({spec.model.name!r}, "
                               f"'{spec.model.name}.fmu')")
        raise FMUError(f"`{names['path']}` {path!r} must end in .fmu (FMI "
                       f"requires the extension); e.g. {example}")
    parent = os.path.dirname(path)
    if not os.path.isdir(parent):
        raise FMUError(f"the directory {parent!r} of `{names['path']}` does "
                       f"not exist; create it first")
    if os.path.isdir(path):
        raise FMUError(f"`{names['path']}` {path!r} is a directory; give a "
                       f"file name ending in .fmu")
    try:                                 # before compiling anything
        check_writable(path, what=f"`{names['path']}`")
    except OutputDirectoryError as exc:
        raise FMUError(str(exc)) from None
    platform, ext = _platform()
    compiler = _find_compiler(cc)

    with tempfile.TemporaryDirectory(prefix="masndo-fmu-") as work:
        src = os.path.join(work, "sources")
        os.makedirs(src)
        for name, text in spec.sources.items():
            _write(os.path.join(src, name), text)
        bindir = os.path.join(work, "binaries", platform)
        os.makedirs(bindir)
        binary = os.path.join(bindir, spec.identifier + ext)
        _compile(compiler, src, binary)
        _write(os.path.join(work, "modelDescription.xml"), spec.xml)
        docdir = os.path.join(work, "documentation")
        os.makedirs(docdir)
        _write(os.path.join(docdir, "_main.html"),
               _documentation(spec, platform, ext))

        try:
            with atomic_file(path, binary=True) as fh:
                _zip(work, fh)
                fh.flush()
                problems = _validate(fh.name)
                if problems:
                    raise FMUError(problems, header=(
                        f"internal error: the FMU of model "
                        f"{spec.model.name!r} does not pass "
                        f"fmpy.validate_fmu (please report):"))
        except OSError as exc:
            raise FMUError(f"could not write {path!r}: {exc}; check "
                           f"that its directory is writable and has "
                           f"space") from None
    return path


def model_description_xml(model, params=None, cs_step=DEFAULT_CS_STEP):
    """The ``modelDescription.xml`` (str) that `export_fmu` writes, without
    compiling anything.  Its GUID depends only on the model's definition,
    the parameter values, ``cs_step`` and the runtime."""
    return _Spec(model, params, cs_step).xml


def fmu_variables(model):
    """The FMU's variable names by role, the naming convention shared with
    `masndo.blocks.plant_block`: a dict with ``inputs`` (``u[k]`` then
    ``dq[l]``), ``states`` (``xq[l]``), ``derivatives`` (``der(xq[l])``),
    ``outputs`` (the states, then ``Dq[l]``) and ``parameters`` (the
    model's, then ``cs_step``), each a list of str in value-reference order.
    """
    model = _resolve_model(model)
    n, m, s = model.n, model.m, model.s
    lev = [(q, l) for q in range(1, n + 1) for l in range(m)]
    states = [f"x{q}[{l}]" for q, l in lev]
    return {
        "inputs": [f"u[{k}]" for k in range(s)] + [f"d{q}[{l}]"
                                                  for q, l in lev],
        "states": states,
        "derivatives": [f"der({x})" for x in states],
        "outputs": states + [f"D{q}[{l}]" for q, l in lev],
        "parameters": list(model.parameters) + ["cs_step"],
    }


# -- the specification of one export -----------------------------------------

class _Spec:
    """Everything about one export but the binary: sources, GUID, XML."""

    def __init__(self, model, params, cs_step, names=None):
        names = names or _names(None)
        self.model = model = _resolve_model(model, names)
        try:
            self.values = model.parameter_values(params)
        except ModelError as exc:
            raise FMUError(str(exc)) from None
        except (TypeError, ValueError) as exc:
            example = dict(list(model.parameters.items())[:1])
            example = " ".join(f"{names['params']} {k}={v:g}"
                               for k, v in example.items()) \
                if names["cli"] else f"params={example!r}"
            raise FMUError(f"model {model.name!r}: every value in "
                           f"`{names['params']}` must be a number ({exc}); "
                           f"e.g. {example}") from None
        self.cs_step = _check_cs_step(cs_step, names)
        if "cs_step" in model.parameters:
            raise FMUError(f"model {model.name!r} has a parameter named "
                           f"'cs_step', which the FMU reserves for the "
                           f"Co-Simulation sub-step; rename it")
        self.identifier = _identifier(model.name)
        try:                        # the hybrid form refuses what it cannot
            self.ex = codegen.plant_expressions(model)      # turn into events
        except ModelError as exc:
            raise FMUError(str(exc)) from None
        self.vr = codegen.value_references(model)
        model_c = codegen.generate_model_source(model, self.values, self.ex)
        runtime = {name: _runtime_text(name) for name in RUNTIME_FILES}
        self.guid = _guid(self.identifier, model_c, runtime, self.cs_step)
        self.sources = {"model.c": model_c,
                        "model_config.h": codegen.generate_config_header(
                            model, self.identifier, self.guid, self.cs_step),
                        **runtime}
        self.xml = _model_description(self)


def _names(options):
    """What the messages call the arguments of `export_fmu`; ``cli`` is
    True when they are command-line options (examples as options)."""
    names = {"model": "model", "path": "path", "params": "params",
             "cs_step": "cs_step", **(options or {})}
    names["cli"] = bool(options)
    return names


def _resolve_model(model, names=None):
    names = names or _names(None)
    from masndo.models import StrictFeedbackModel, get_model
    if isinstance(model, type) and issubclass(model, StrictFeedbackModel):
        model = model()
    if isinstance(model, StrictFeedbackModel):
        return model
    if isinstance(model, str):
        try:
            return get_model(model)
        except ModelError as exc:
            raise FMUError(str(exc)) from None
    example = "paper" if names["cli"] else \
        "export_fmu('paper', 'paper.fmu')"
    raise FMUError(f"`{names['model']}` must be a StrictFeedbackModel or the "
                   f"name of a shipped model (masndo models); found "
                   f"{model!r}; e.g. {example}")


def _check_cs_step(cs_step, names=None):
    names = names or _names(None)
    name = names["cs_step"]
    example = f"{name} {DEFAULT_CS_STEP}" if names["cli"] else \
        f"{name}={DEFAULT_CS_STEP}"
    try:
        h = float(cs_step)
    except (TypeError, ValueError):
        raise FMUError(f"`{name}` must be a number (the Co-Simulation RK4 "
                       f"sub-step in seconds); found {cs_step!r}; e.g. "
                       f"{example}") from None
    if isinstance(cs_step, (bool, np.bool_)) or not (np.isfinite(h) and
                                                      h > 0):
        raise FMUError(f"`{name}` must be finite and > 0 (the Co-Simulation"
                       f" RK4 sub-step in seconds); found {cs_step!r}; e.g. "
                       f"{example}")
    return h


def _identifier(name):
    ident = "".join(ch if ch.isalnum() and ch.isascii() else "_"
                    for ch in str(name))
    return f"masndo_{ident}"


def _runtime_text(name):
    return resources.files("masndo.fmu").joinpath("c", name).read_text(
        encoding="utf-8")


def _guid(identifier, model_c, runtime, cs_step):
    h = hashlib.sha256()
    for part in (identifier, model_c, *(runtime[k] for k in sorted(runtime)),
                 repr(float(cs_step))):
        h.update(part.encode("utf-8"))
        h.update(b"\0")
    return "{" + str(uuid.UUID(bytes=h.digest()[:16], version=5)) + "}"


# -- modelDescription.xml ------------------------------------------------------

def _model_description(spec):
    from masndo import __version__
    model, ex, vr = spec.model, spec.ex, spec.vr
    names = fmu_variables(model)
    nx, s = model.n * model.m, model.s
    root = ET.Element("fmiModelDescription", {
        "fmiVersion": "2.0",
        "modelName": f"masndo.{model.name}",
        "guid": spec.guid,
        "description": f"masndo agent plant '{model.name}': "
                       f"{model.description} (n={model.n}, m={model.m}, "
                       f"s={model.s})",
        "generationTool": f"masndo {__version__} (masndo.fmu.export)",
        "variableNamingConvention": "flat",
        "numberOfEventIndicators": str(ex.nz)})
    common = {"modelIdentifier": spec.identifier,
              "canGetAndSetFMUstate": "true",
              "canSerializeFMUstate": "false",
              "providesDirectionalDerivative": "true",
              "canNotUseMemoryManagementFunctions": "false",
              "canBeInstantiatedOnlyOncePerProcess": "false",
              "needsExecutionTool": "false"}
    me = ET.SubElement(root, "ModelExchange", {
        **common, "completedIntegratorStepNotNeeded": "true"})
    cs = ET.SubElement(root, "CoSimulation", {
        **common, "canHandleVariableCommunicationStepSize": "true",
        "canInterpolateInputs": "false", "maxOutputDerivativeOrder": "0",
        "canRunAsynchronuously": "false"})
    for kind in (me, cs):
        files = ET.SubElement(kind, "SourceFiles")
        for f in SOURCE_FILES:
            ET.SubElement(files, "File", {"name": f})
    cats = ET.SubElement(root, "LogCategories")
    for name, text in (
            ("logStatusError", "why a call returned fmi2Error (on by "
                               "default)"),
            ("logStatusWarning", "warnings and discarded status queries "
                                 "(on by default)"),
            ("logCalls", "every FMI call (with loggingOn)")):
        ET.SubElement(cats, "Category", {"name": name, "description": text})
    ET.SubElement(root, "DefaultExperiment", {
        "startTime": "0.0", "stopTime": "10.0", "tolerance": "1e-06"})

    mv = ET.SubElement(root, "ModelVariables")
    index = {}                      # name -> 1-based index in ModelVariables

    def variable(name, ref, desc, attrs, real):
        index[name] = len(index) + 1
        sv = ET.SubElement(mv, "ScalarVariable", {
            "name": name, "valueReference": str(ref), "description": desc,
            **attrs})
        ET.SubElement(sv, "Real", real)

    lev = [(q, l) for q in range(1, model.n + 1) for l in range(model.m)]
    for k in range(s):
        variable(names["inputs"][k], vr.u + k, f"control input u_{k}",
                 {"causality": "input", "variability": "continuous"},
                 {"start": "0.0"})
    for i, (q, l) in enumerate(lev):
        variable(names["inputs"][s + i], vr.d + i,
                 f"external disturbance d^{q}_{l} (enters dx^{q}_{l}/dt)",
                 {"causality": "input", "variability": "continuous"},
                 {"start": "0.0"})
    for i, (q, l) in enumerate(lev):
        variable(names["states"][i], vr.x + i,
                 f"state x^{q}_{l} (continuous state and output; its start "
                 f"value is the initial state)",
                 {"causality": "output", "variability": "continuous",
                  "initial": "exact"}, {"start": "0.0"})
    for i, (q, l) in enumerate(lev):
        variable(names["derivatives"][i], vr.dx + i,
                 f"time derivative of x^{q}_{l}",
                 {"causality": "local", "variability": "continuous",
                  "initial": "calculated"},
                 {"derivative": str(index[names["states"][i]])})
    for i, (q, l) in enumerate(lev):
        variable(names["outputs"][nx + i], vr.D + i,
                 f"compound disturbance D^{q}_{l} = DeltaF^{q}_{l}(x) + "
                 f"d^{q}_{l}",
                 {"causality": "output", "variability": "continuous",
                  "initial": "calculated"}, {})
    for i, k in enumerate(model.parameters):
        variable(k, vr.p + i, f"model parameter {k} (default "
                 f"{float(model.parameters[k])!r})",
                 {"causality": "parameter", "variability": "fixed",
                  "initial": "exact"}, {"start": repr(spec.values[k])})
    variable("cs_step", vr.cs_step,
             "Co-Simulation only: fixed RK4 sub-step (s); the last sub-step "
             "of each fmi2DoStep is shortened to land on the communication "
             "point", {"causality": "parameter", "variability": "fixed",
                       "initial": "exact"},
             {"start": repr(spec.cs_step)})

    ms = ET.SubElement(root, "ModelStructure")
    sym_index = {}
    for i, sym in enumerate(ex.x):
        sym_index[sym] = index[names["states"][i]]
    for k, sym in enumerate(ex.u):
        sym_index[sym] = index[names["inputs"][k]]
    for i, sym in enumerate(ex.d):
        sym_index[sym] = index[names["inputs"][s + i]]
    par_index = {sym: index[k] for sym, k in zip(ex.p, model.parameters)}
    knowns = list(ex.x) + list(ex.u) + list(ex.d)
    # at initialization a mode is sign(z_k) at the initial state: the
    # initial unknowns depend on what its indicator depends on
    mode_deps = {mode: ex.z[k].free_symbols for k, mode in
                 enumerate(ex.modes)}

    def deps(jac_rows):
        """(indices, kinds) of the knowns an expression depends on."""
        out = []
        for sym, entry in jac_rows:
            if entry.is_zero is True:
                continue
            if not entry.free_symbols:
                kind = "constant"
            elif entry.free_symbols <= set(ex.p):
                kind = "fixed"
            else:                   # states, inputs or modes
                kind = "dependent"
            out.append((sym_index[sym], kind))
        return sorted(out)

    def unknown(parent, name, dep):
        attrs = {"index": str(index[name]),
                 "dependencies": " ".join(str(i) for i, _ in dep)}
        if dep:
            attrs["dependenciesKind"] = " ".join(k for _, k in dep)
        ET.SubElement(parent, "Unknown", attrs)

    J = {y: [[(sym, entry) for sym, entry in zip(
        knowns, list(ex.jac[(y, "x")].row(i)) + list(ex.jac[(y, "u")].row(i))
        + list(ex.jac[(y, "d")].row(i)))] for i in range(nx)]
        for y in ("f", "D")}
    outputs = ET.SubElement(ms, "Outputs")
    for i in range(nx):
        unknown(outputs, names["states"][i],
                [(index[names["states"][i]], "constant")])
    for i in range(nx):
        unknown(outputs, names["outputs"][nx + i], deps(J["D"][i]))
    derivs = ET.SubElement(ms, "Derivatives")
    for i in range(nx):
        unknown(derivs, names["derivatives"][i], deps(J["f"][i]))
    # Initialization: the knowns are the inputs, the states (initial
    # exact) and the parameters, so the parameters appear too.
    initial = ET.SubElement(ms, "InitialUnknowns")
    rows = ([(names["derivatives"][i], ex.f[i], J["f"][i])
             for i in range(nx)]
            + [(names["outputs"][nx + i], ex.D[i], J["D"][i])
               for i in range(nx)])
    for name, expr, jrow in sorted(rows, key=lambda r: index[r[0]]):
        dep = {i for i, _ in deps(jrow)}
        dep |= {par_index[p] for p in expr.free_symbols if p in par_index}
        for mode in expr.free_symbols & set(mode_deps):
            dep |= {par_index.get(v, sym_index.get(v)) for v in
                    mode_deps[mode]}
        ET.SubElement(initial, "Unknown", {
            "index": str(index[name]),
            "dependencies": " ".join(str(i) for i in sorted(dep))})

    ET.indent(root, space="  ")
    return ('<?xml version="1.0" encoding="UTF-8"?>\n'
            + ET.tostring(root, encoding="unicode") + "\n")


# -- building ---------------------------------------------------------------

def _platform():
    import fmpy
    if fmpy.platform not in ("linux64", "darwin64"):
        raise FMUError(f"export_fmu compiles with gcc/clang for linux64 and "
                       f"darwin64, not {fmpy.platform}; build on one of "
                       f"those, or compile the sources/ of an exported FMU "
                       f"with your platform's compiler")
    return fmpy.platform, fmpy.sharedLibraryExtension


def _find_compiler(cc):
    cc = cc or os.environ.get("CC") or "gcc"
    found = shutil.which(cc)
    if found is None:
        raise FMUError(f"C compiler {cc!r} not found; install one (Debian/"
                       f"Ubuntu: `apt-get install gcc`) or name it with "
                       f"cc=... or the CC environment variable")
    return found


def _compile(compiler, srcdir, binary, sources=SOURCE_FILES):
    """Compile `sources` (file names in `srcdir`) into the shared library
    `binary`; FMUError with the compiler's stderr if it fails."""
    cmd = [compiler, *_CFLAGS, "-I", srcdir, "-o", binary,
           *[os.path.join(srcdir, f) for f in sources], "-lm"]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True,
                              timeout=600)
    except (OSError, subprocess.SubprocessError) as exc:
        raise FMUError(f"could not run the C compiler {compiler!r}: {exc}; "
                       f"check the compiler or pass another with cc=...") \
            from None
    if proc.returncode != 0 or not os.path.isfile(binary):
        stderr = (proc.stderr or "").strip() or "(no output on stderr)"
        raise FMUError(
            f"the C compiler failed (exit status {proc.returncode}) on the "
            f"generated code:\n  $ {' '.join(cmd)}\n{stderr}\nCheck that "
            f"{compiler!r} is a working C99 compiler (e.g. gcc); if it is, "
            f"this is a bug in masndo.fmu, please report it with this "
            f"message")


def _write(path, text):
    with open(path, "w", encoding="utf-8", newline="\n") as fh:
        fh.write(text)


def _zip(root, target):
    with zipfile.ZipFile(target, "w", zipfile.ZIP_DEFLATED) as zf:
        for dirpath, dirnames, filenames in os.walk(root):
            dirnames.sort()
            for name in sorted(filenames):
                full = os.path.join(dirpath, name)
                arc = os.path.relpath(full, root).replace(os.sep, "/")
                info = zipfile.ZipInfo(arc, date_time=_FIXED_ZIP_TIME)
                info.compress_type = zipfile.ZIP_DEFLATED
                info.external_attr = (0o755 if arc.startswith("binaries/")
                                      else 0o644) << 16
                with open(full, "rb") as fh:
                    zf.writestr(info, fh.read())


def _validate(fmu_path):
    from fmpy.validation import validate_fmu
    return validate_fmu(fmu_path)


def _events_capability(spec):
    nz = spec.ex.nz
    return "no events" if not nz else \
        f"{nz} event indicator{'s' if nz > 1 else ''} (state events)"


def _events_section(spec):
    """The documentation's Events section ('' without events)."""
    hyb = spec.model.hybrid
    if hyb is None:
        return ""
    rows = "\n".join(
        f"<tr><td>{k}</td><td><code>{html.escape(str(z))}</code></td>"
        f"<td>{html.escape(kind)}</td><td><code>{html.escape(src)}</code>"
        f"</td></tr>" for k, (z, kind, src) in enumerate(
            zip(hyb.indicators, hyb.kinds, hyb.sources)))
    return f"""<h2>Events</h2>
<p>The right-hand side is the model's hybrid form: smooth given one mode
per event indicator, <code>mode_k = sign(z_k)</code>, set at
<code>fmi2ExitInitializationMode</code> from the initial state and at every
event from the current state (<code>fmi2NewDiscreteStates</code>; no time
events, the states are never reset).  <code>fmi2GetEventIndicators</code>
reports the indicators with a hysteresis of {EVENT_HYSTERESIS!r}
(<code>mode_k z_k + eps</code> where the mode is not 0, <code>|z_k| - eps</code>
where it is): an event happens when <code>z_k</code> has moved that far past
zero.  Co-Simulation locates each such change inside
<code>fmi2DoStep</code> by bisection of the RK4 sub-step to
{EVENT_TIME_TOL!r} s, switches the modes there and completes the sub-step;
more than {CHATTER_EVENTS} events in a row, each within {CHATTER_GAP!r} max(1, |t|) s
of the one before (chattering modes: a sliding mode the model does not
describe), fail the call (<code>fmi2DoStep</code>, or
<code>fmi2NewDiscreteStates</code> in Model Exchange), as masndo's own
drivers refuse the run.</p>
<table border="1"><tr><th>k</th><th>z_k</th><th>kind</th><th>from</th></tr>
{rows}
</table>
"""


def _documentation(spec, platform, ext):
    model = spec.model
    names = fmu_variables(model)
    rows = []
    for role, items in (("input", names["inputs"]),
                        ("output (state)", names["states"]),
                        ("output", names["outputs"][len(names["states"]):]),
                        ("parameter", names["parameters"])):
        for n in items:
            start = ""
            if role == "parameter":
                start = repr(spec.values.get(n, spec.cs_step))
            rows.append(f"<tr><td><code>{html.escape(n)}</code></td>"
                        f"<td>{role}</td><td>{start}</td></tr>")
    build = (f"gcc {' '.join(_CFLAGS)} -I sources -o binaries/{platform}/"
             f"{spec.identifier}{ext} "
             + " ".join(f"sources/{f}" for f in SOURCE_FILES) + " -lm")
    return f"""<!DOCTYPE html>
<html><head><meta charset="utf-8">
<title>{html.escape(spec.identifier)}</title></head>
<body>
<h1>masndo plant <code>{html.escape(model.name)}</code></h1>
<p>{html.escape(model.description)} (n={model.n}, m={model.m},
s={model.s}).  {html.escape(model.citation)}</p>
<p>FMI 2.0, Model Exchange and Co-Simulation, exported by masndo from the
model's symbolic definition.  GUID <code>{html.escape(spec.guid)}</code>.</p>
<h2>Dynamics</h2>
<pre>dx^q/dt = F^q(x) + G^q(x) x^(q+1) + DeltaF^q(x) + d^q   (x^(n+1) = u)
D^q     = DeltaF^q(x) + d^q                           (outputs Dq[l])</pre>
<h2>Variables</h2>
<p>Names follow masndo's plant block (<code>masndo.blocks.plant_block</code>):
inputs <code>u[k]</code> and <code>dq[l]</code>, states <code>xq[l]</code>
(continuous states and outputs), outputs <code>Dq[l]</code>.  The initial
state is the start value of <code>xq[l]</code> (default 0): set it with
<code>fmi2SetReal</code> before <code>fmi2ExitInitializationMode</code>.
Parameters are fixed: set them the same way.</p>
<table border="1"><tr><th>name</th><th>role</th><th>start</th></tr>
{chr(10).join(rows)}
</table>
<h2>Co-Simulation</h2>
<p>Classical RK4 with the fixed sub-step <code>cs_step</code> (default
{spec.cs_step!r} s), inputs held over each communication step; the last
sub-step of a step is shortened to land exactly on the communication
point.  Global error O(cs_step^4).</p>
{_events_section(spec)}<h2>Capabilities</h2>
<p>Exact directional derivatives (from the symbolic Jacobians), get/set
FMU state (no serialization), {_events_capability(spec)}, logging categories
<code>logStatusError</code>, <code>logStatusWarning</code>,
<code>logCalls</code>.  Needs only libc and libm.</p>
<h2>Rebuilding</h2>
<pre>{html.escape(build)}</pre>
<p>The sources are <code>sources/model.c</code> (generated) and
<code>sources/masndo_fmu.c</code> (the generic runtime).</p>
</body></html>
"""
