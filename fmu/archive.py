"""Open and check an FMU archive before anything is instantiated.

`check_fmu` reads an ``.fmu`` file without extracting it and refuses, with an
`FMUError` that names the file, the problem and the fix, anything the import
block cannot use: a missing file, a file that is not a zip archive, an
archive without ``modelDescription.xml``, an FMI version other than 2.0, an
FMU without the interface asked for (Model Exchange), and an FMU without a
binary for this platform.  `extract_fmu` then unzips the archive into one
fresh temporary folder (``fmpy.extract``), which its caller owns and removes.

Only the standard library and fmpy are used: ``zipfile`` to look inside,
``fmpy.read_model_description`` to read the description.
"""

import os
import shutil
import tempfile
import zipfile
import xml.etree.ElementTree as ET
from pathlib import Path

import fmpy
from fmpy.model_description import read_model_description

from masndo.errors import FMUError, SettingsError

__all__ = ["SUPPORTED_FMI_VERSIONS", "PLATFORM", "UNZIP_PREFIX",
           "check_fmu", "extract_fmu", "remove_folder"]

#: FMI versions the import block supports.
SUPPORTED_FMI_VERSIONS = ("2.0",)

#: The FMI 2.0 platform folder of this machine (``binaries/<PLATFORM>/``).
PLATFORM = fmpy.platform

#: Prefix of the temporary folders `extract_fmu` creates.
UNZIP_PREFIX = "masndo-fmu-"

_KINDS = {"ModelExchange": "Model Exchange", "CoSimulation": "Co-Simulation"}


def check_fmu(path, kind="ModelExchange"):
    """Check the FMU file at `path` and read its model description.

    Nothing is extracted and no binary is loaded.

    Parameters
    ----------
    path : str or os.PathLike
        The ``.fmu`` file.
    kind : {'ModelExchange', 'CoSimulation'}
        The FMI interface the caller needs.

    Returns
    -------
    fmpy.model_description.ModelDescription

    Raises
    ------
    FMUError
        The file is missing or not an FMU, its FMI version is not 2.0, it
        lacks the `kind` interface or a binary for this platform.  Each
        message names the file, the problem and the fix; the interface and
        binary problems are reported together when both occur.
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
            version = _fmi_version(zf, where)
    except zipfile.BadZipFile as exc:
        raise FMUError(f"{where}: the zip archive is damaged ({exc}). Copy "
                       f"or export the FMU again.") from exc
    _check_version(version, where)
    try:
        md = read_model_description(str(path), validate=True)
    except Exception as exc:   # fmpy raises ValidationError or Exception
        problems = list(getattr(exc, "problems", None) or [str(exc)])
        raise FMUError(problems + [
            f"fix the description (`fmpy validate {path.name}` lists the "
            f"problems) or export the FMU again"],
            header=f"{where}: modelDescription.xml is not a valid FMI 2.0 "
                   f"description:") from exc
    problems = _interface_problems(md, kind, names)
    if problems:
        raise FMUError(problems, header=f"{where}: cannot be used as a "
                                        f"{_KINDS[kind]} FMU:")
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
    """The ``fmiVersion`` attribute of the archive's description."""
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
    return version


def _check_version(version, where):
    if version in SUPPORTED_FMI_VERSIONS:
        return
    if version.startswith("1."):
        name = "FMI 1.0"
    elif version.startswith("3."):
        name = "FMI 3.0"
    else:
        name = f"an unknown FMI version ({version!r})"
    supported = ", ".join(SUPPORTED_FMI_VERSIONS)
    raise FMUError(f"{where}: is {name} (fmiVersion=\"{version}\"); masndo "
                   f"imports FMI {supported} only (supported versions: "
                   f"{supported}). Export the model as an FMI 2.0 FMU from "
                   f"its tool.")


def _interface_problems(md, kind, names):
    """Every reason the archive lacks the `kind` interface or a binary."""
    problems = []
    iface = md.modelExchange if kind == "ModelExchange" else md.coSimulation
    if iface is None:
        has = [_KINDS[k] for k, i in (("ModelExchange", md.modelExchange),
                                      ("CoSimulation", md.coSimulation))
               if i is not None]
        msg = (f"it has no {_KINDS[kind]} interface (it declares "
               f"{' and '.join(has) or 'no interface'} only).")
        if kind == "ModelExchange" and md.coSimulation is not None:
            msg += (" A continuous python-control block is called at trial "
                    "points of the solver, which a Co-Simulation FMU cannot "
                    "serve. Wrap it as a sampled (discrete-time) block "
                    "with masndo.fmu.FMUSlave(path, dt=h), or export the "
                    "model with Model Exchange (most tools export both).")
        else:
            msg += f" Export the model with {_KINDS[kind]}."
        problems.append(msg)
        identifiers = [i.modelIdentifier for i in (md.modelExchange,
                                                   md.coSimulation) if i]
    else:
        identifiers = [iface.modelIdentifier]
    ext = fmpy.sharedLibraryExtension
    lib = f"binaries/{PLATFORM}/{identifiers[0]}{ext}" if identifiers \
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
        problems.append(
            f"it has no binary for this platform ({PLATFORM}): expected "
            f"{lib}; binaries found: "
            f"{', '.join(found) if found else 'none'}. {fix}")
    return problems


def _summary(names, limit=8):
    shown = [n for n in names if not n.endswith("/")][:limit]
    more = len(names) - len(shown)
    text = ", ".join(shown) if shown else "no files"
    return text + (f" and {more} more" if more > 0 else "")
