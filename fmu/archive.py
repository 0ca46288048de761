"""Open and check an FMU archive before anything is instantiated.

`check_fmu` reads an ``.fmu`` file without extracting it and refuses, with an
`FMUError` that names the file, the problem and the fix, anything the import
blocks cannot use: a missing file, a file that is not a zip archive, an
archive without ``modelDescription.xml``, an FMI version other than 2.0 or
3.0 (FMI 1.0 is refused), an FMU without the interface asked for (Model
Exchange or Co-Simulation), and an FMU without a binary for this platform
(``binaries/<PLATFORM>/`` for FMI 2.0, ``binaries/<PLATFORM_TUPLE>/`` for
FMI 3.0).  The problems of one file are reported together.  `extract_fmu`
then unzips the archive into one fresh temporary folder (``fmpy.extract``),
which its caller owns and removes.

Only the standard library and fmpy are used: ``zipfile`` to look inside,
``fmpy.read_model_description`` to read the description.
"""

import os
import shutil
import tempfile
import zipfile
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Literal

import fmpy
from fmpy.model_description import ModelDescription, read_model_description

from masndo.errors import FMUError, SettingsError

__all__ = ["SUPPORTED_FMI_VERSIONS", "PLATFORM", "PLATFORM_TUPLE",
           "UNZIP_PREFIX",
           "check_fmu", "extract_fmu", "remove_folder"]

#: FMI versions the import blocks support (``fmiVersion`` "3.0" and its
#: minor releases "3.x" are FMI 3.0).
SUPPORTED_FMI_VERSIONS = ("2.0", "3.0")

#: The FMI 2.0 platform folder of this machine (``binaries/<PLATFORM>/``).
PLATFORM = fmpy.platform

#: The FMI 3.0 platform folder of this machine
#: (``binaries/<PLATFORM_TUPLE>/``).
PLATFORM_TUPLE = fmpy.platform_tuple

#: Prefix of the temporary folders `extract_fmu` creates.
UNZIP_PREFIX = "masndo-fmu-"

_KINDS = {"ModelExchange": "Model Exchange", "CoSimulation": "Co-Simulation"}


def check_fmu(path: str | os.PathLike[str],
              kind: Literal["ModelExchange", "CoSimulation"] = "ModelExchange",
              ) -> ModelDescription:
    """Check the FMU file at `path` and read its model description.

    Nothing is extracted and no binary is loaded.  The import blocks
    (`FMUPlant`, `FMUSlave`) call it before anything else.

    Parameters
    ----------
    path : str or os.PathLike
        The ``.fmu`` file.
    kind : {'ModelExchange', 'CoSimulation'}
        The FMI interface the caller needs.

    Returns
    -------
    fmpy.model_description.ModelDescription
        The description, as ``fmpy.read_model_description`` reads it
        (validated).

    Raises
    ------
    FMUError
        The file is missing or not an FMU, its FMI version is neither 2.0
        nor 3.0, its description is not valid, it lacks the `kind`
        interface or a binary for this platform.  Each message names the
        file, the problem and the fix; the description, interface and
        binary problems are reported together.
    SettingsError
        `kind` is neither ``'ModelExchange'`` nor ``'CoSimulation'``.

    Examples
    --------
    >>> from masndo.fmu import check_fmu, export_fmu
    >>> path = export_fmu("paper", "paper.fmu")
    >>> md = check_fmu(path)
    >>> md.fmiVersion, md.modelName, md.numberOfContinuousStates
    ('2.0', 'masndo.paper', 4)
    >>> check_fmu(path, "CoSimulation").coSimulation.modelIdentifier
    'masndo_paper'
    >>> check_fmu("missing.fmu")
    Traceback (most recent call last):
    ...
    masndo.errors.FMUError: FMU file 'missing.fmu': no such file (working
    directory '...'). Give the path of an existing .fmu file.
    """
    if kind not in _KINDS:
        raise SettingsError(f"`kind` must be one of {sorted(_KINDS)}, "
                            f"not {kind!r}")
    path = Path(path)
    where = f"FMU file '{path}'"
    if not path.exists():
        raise FMUError(f"{where}: no such file (working directory "
                       f"'{os.getcwd()}'). Give the path of an existing "
                       f".fmu file.")
    if path.is_dir():
        raise FMUError(f"{where}: is a directory, not an .fmu archive. "
                       f"Give the .fmu file itself (an extracted FMU can be "
                       f"zipped back: its modelDescription.xml at the top "
                       f"of the archive).")
    if not zipfile.is_zipfile(path):
        raise FMUError(f"{where}: is not a zip archive, so not an FMU (an "
                       f"FMU is a zip file with modelDescription.xml and "
                       f"binaries/). Check that the file is the FMU the tool "
                       f"exported and that it was copied completely.")
    try:
        with zipfile.ZipFile(path) as zf:
            names = zf.namelist()
            if "modelDescription.xml" not in names:
                raise FMUError(
                    f"{where}: the archive has no modelDescription.xml at "
                    f"its top level (it holds {_summary(names)}). Export "
                    f"the FMU again from its tool; if the description is "
                    f"in a sub-folder, zip that folder's contents instead.")
            root, version = _fmi_version(zf, where)
    except zipfile.BadZipFile as exc:
        raise FMUError(f"{where}: the zip archive is damaged ({exc}). Copy "
                       f"or export the FMU again.") from exc
    major = _check_version(version, where)
    problems = _interface_problems(root, major, kind, names)
    try:
        md = read_model_description(str(path), validate=True)
    except Exception as exc:   # fmpy raises ValidationError or Exception
        invalid = list(getattr(exc, "problems", None) or [str(exc)])
        raise FMUError(
            [f"modelDescription.xml is not a valid FMI {major}.0 "
             f"description: {p.strip()}" for p in invalid]
            + problems
            + [f"fix the description (`fmpy validate {path.name}` lists "
               f"the problems) or export the FMU again"],
            header=_header(where, major, kind)) from exc
    if problems:
        raise FMUError(problems, header=_header(where, major, kind))
    return md


def extract_fmu(path, tempdir=None):
    """Unzip the FMU at `path` into a fresh temporary folder.

    Parameters
    ----------
    path : str or os.PathLike
        An FMU already checked by `check_fmu`.
    tempdir : str or os.PathLike, optional
        The parent of the new folder (the system's temporary directory by
        default).  The folder is named ``masndo-fmu-*``.

    Returns
    -------
    pathlib.Path
        The new folder; the caller owns it and removes it with
        `remove_folder`.  On failure nothing is left behind.
    """
    folder = Path(tempfile.mkdtemp(prefix=UNZIP_PREFIX, dir=tempdir))
    try:
        fmpy.extract(str(path), unzipdir=str(folder))
    except Exception as exc:
        remove_folder(folder)
        raise FMUError(f"FMU file '{path}': could not be extracted into "
                       f"'{folder}' ({exc}). Check the free space and the "
                       f"archive's member names.") from exc
    return folder


def remove_folder(folder):
    """Remove an unzip folder made by `extract_fmu` (missing is fine)."""
    if folder is not None:
        shutil.rmtree(folder, ignore_errors=True)


def _fmi_version(zf, where):
    """The root element and ``fmiVersion`` of the archive's description."""
    try:
        with zf.open("modelDescription.xml") as f:
            root = ET.parse(f).getroot()
    except ET.ParseError as exc:
        raise FMUError(f"{where}: modelDescription.xml is not well-formed "
                       f"XML ({exc}). Export the FMU again.") from exc
    version = root.get("fmiVersion")
    if root.tag != "fmiModelDescription" or version is None:
        raise FMUError(f"{where}: modelDescription.xml has no "
                       f"<fmiModelDescription fmiVersion=...> root (found "
                       f"<{root.tag}>). Export the FMU again.")
    return root, version


def _check_version(version, where):
    """The major version (2 or 3) of a supported `version`; else raise."""
    if version == "2.0":
        return 2
    if version.startswith("3."):
        return 3
    if version.startswith("1."):
        name = "FMI 1.0"
    else:
        name = f"an unknown FMI version ({version!r})"
    supported = ", ".join(SUPPORTED_FMI_VERSIONS)
    raise FMUError(f"{where}: is {name} (fmiVersion=\"{version}\"); masndo "
                   f"imports FMI 2.0 and FMI 3.0 only (supported versions: "
                   f"{supported}). Export the model as an FMI 2.0 FMU (or "
                   f"FMI 3.0) from its tool.")


def _header(where, major, kind):
    supported = ", ".join(SUPPORTED_FMI_VERSIONS)
    return (f"{where}: cannot be used as a {_KINDS[kind]} FMU (it is FMI "
            f"{major}.0; supported versions: {supported}):")


def _interface_problems(root, major, kind, names):
    """Every reason the archive lacks the `kind` interface or a binary,
    from the description's root element (before fmpy reads it)."""
    problems = []
    elements = {k: root.find(k) for k in _KINDS}
    iface = elements[kind]
    if iface is None:
        has = [_KINDS[k] for k in _KINDS if elements[k] is not None]
        msg = (f"it has no {_KINDS[kind]} interface (it declares "
               f"{' and '.join(has) or 'no interface'} only).")
        if kind == "ModelExchange" and elements["CoSimulation"] is not None:
            msg += (" A continuous python-control block is called at trial "
                    "points of the solver, which a Co-Simulation FMU cannot "
                    "serve. Wrap it as a sampled (discrete-time) block "
                    "with masndo.fmu.FMUSlave(path, dt=h), or export the "
                    "model with Model Exchange (most tools export both).")
        else:
            msg += f" Export the model with {_KINDS[kind]}."
        problems.append(msg)
        identifiers = [e.get("modelIdentifier") for e in elements.values()
                       if e is not None and e.get("modelIdentifier")]
    else:
        identifiers = [iface.get("modelIdentifier")] \
            if iface.get("modelIdentifier") else []
    ext = fmpy.sharedLibraryExtension
    folder = PLATFORM if major == 2 else PLATFORM_TUPLE
    lib = f"binaries/{folder}/{identifiers[0]}{ext}" if identifiers \
        else None
    if lib is not None and lib not in names:
        found = sorted(n for n in names
                       if n.startswith("binaries/") and not n.endswith("/"))
        has_sources = any(n.startswith("sources/") and n.endswith(".c")
                          for n in names)
        fix = ("Rebuild it for this platform from its sources/ (`fmpy "
               "compile FILE.fmu`) or export it on this platform."
               if has_sources else
               "Export it on this platform (it ships no sources/ to "
               "rebuild from).")
        other = PLATFORM_TUPLE if major == 2 else PLATFORM
        misplaced = f"binaries/{other}/{identifiers[0]}{ext}"
        if misplaced in names:
            if major == 3:
                fix = (f"{misplaced} is in the FMI 2.0 folder of this "
                       f"platform; an FMI 3.0 FMU keeps it in "
                       f"binaries/{PLATFORM_TUPLE}/. Move it there if it "
                       f"implements FMI 3.0. Export the model as an FMI "
                       f"2.0 FMU if it was built for FMI 2.0.")
            else:
                fix = (f"{misplaced} is in the FMI 3.0 folder of this "
                       f"platform; an FMI 2.0 FMU keeps it in "
                       f"binaries/{PLATFORM}/. Move it there if it "
                       f"implements FMI 2.0.")
        problems.append(
            f"it has no binary for this platform ({folder}): expected "
            f"{lib}; binaries found: "
            f"{', '.join(found) if found else 'none'}. {fix}")
    return problems


def _summary(names, limit=8):
    shown = [n for n in names if not n.endswith("/")][:limit]
    more = len(names) - len(shown)
    text = ", ".join(shown) if shown else "no files"
    return text + (f" and {more} more" if more > 0 else "")
