"""The FMU import block (`masndo.fmu.block.FMUPlant`) on a hand-written FMU.

The FMU is not produced by masndo's exporter: ``tests/fmus/handwritten/``
holds a forced, damped Duffing oscillator written by hand in C against
fmpy's FMI 2.0 headers, with its hand-written modelDescription.xml.  A
session fixture compiles it with gcc and zips it into .fmu archives (Model
Exchange, and a Co-Simulation-only variant).

Oracles: the exact solution of the linear case (``expm``), fmpy's own
``simulate_fmu`` (CVode at a tighter tolerance) for the nonlinear case, the
analytic Jacobians, and a fresh block for purity.  Errors are scaled by the
tolerances asked for, ``e = |y - y_ref| / (atol + rtol |y_ref|)``, RMS over
the compared signals, and must stay below 5 at every output time.

Every bad FMU of the issue has its own test, and each checks that no unzip
folder is left behind (the blocks unzip into a per-test folder).
"""

import copy
import shutil
import subprocess
import zipfile
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg
import control as ct
import fmpy

from masndo.errors import FMUError, FMICallError
from masndo.fmu.archive import PLATFORM, check_fmu
from masndo.fmu.block import FMUPlant

from helpers import unzip_folders as _folders

HERE = Path(__file__).parent / "fmus" / "handwritten"
GUID = "{5b1c2a9e-7d3f-4c61-9a0e-6f2d8b4c1e77}"
K, C = 4.0, 0.4                  # the FMU's default stiffness and damping
RTOL, ATOL = 1e-6, 1e-8          # the tolerances asked of python-control
SOLVER = dict(method="Radau", rtol=RTOL, atol=ATOL)   # see the oracles

ME_ELEMENT = ('<ModelExchange modelIdentifier="oscillator" '
              'providesDirectionalDerivative="true" '
              'completedIntegratorStepNotNeeded="true"/>')
CS_ELEMENT = ('<CoSimulation modelIdentifier="oscillator" '
              'canHandleVariableCommunicationStepSize="true"/>')


# --------------------------------------------------------------- fixtures

def _zip(path, members):
    """Write the zip `path` from ``{archive name: bytes or Path}``."""
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zf:
        for name, data in members.items():
            if isinstance(data, Path):
                data = data.read_bytes()
            zf.writestr(name, data)
    return path


@pytest.fixture(scope="session")
def build(tmp_path_factory):
    """The hand-written FMU compiled: ``{'so', 'xml', 'c', 'dir'}``."""
    gcc = shutil.which("gcc")
    if gcc is None:
        pytest.skip("gcc is needed to build the hand-written test FMU")
    out = tmp_path_factory.mktemp("handwritten")
    so = out / "oscillator.so"
    headers = Path(fmpy.__file__).parent / "c-code"
    subprocess.run([gcc, "-std=c99", "-O2", "-Wall", "-Wextra", "-shared",
                    "-fPIC", f"-I{headers}", str(HERE / "oscillator.c"),
                    "-o", str(so)], check=True, capture_output=True)
    return {"so": so, "xml": (HERE / "modelDescription.xml").read_text(),
            "c": HERE / "oscillator.c", "dir": out}


def _members(build, xml=None, binaries=True):
    m = {"modelDescription.xml": xml if xml is not None else build["xml"],
         "sources/oscillator.c": build["c"]}
    if binaries:
        m[f"binaries/{PLATFORM}/oscillator.so"] = build["so"]
    return m


@pytest.fixture(scope="session")
def me_fmu(build):
    """The Model Exchange FMU (the one the block imports)."""
    return _zip(build["dir"] / "oscillator.fmu", _members(build))


@pytest.fixture(scope="session")
def cs_fmu(build):
    """The same model declared Co-Simulation only."""
    xml = build["xml"].replace(ME_ELEMENT, CS_ELEMENT)
    assert CS_ELEMENT in xml
    return _zip(build["dir"] / "oscillator_cs.fmu", _members(build, xml))


def scaled_error(y, y_ref, rtol=RTOL, atol=ATOL):
    """Per-time RMS over signals of |y - y_ref| / (atol + rtol |y_ref|)."""
    e = np.abs(y - y_ref) / (atol + rtol * np.abs(y_ref))
    return np.sqrt(np.mean(e ** 2, axis=0))


def _f(x, u, k=K, c=C, eps=0.0):
    """The oscillator's equations, written again here as the oracle."""
    acc = -k * x[0] - c * x[1] - eps * x[0] ** 3 + u[0]
    return np.array([x[1], acc]), np.array([x[0], acc])


# ------------------------------------------------------ block and names

def test_block_is_a_nonlinear_iosystem_with_the_fmu_names(me_fmu, unzip):
    with FMUPlant(me_fmu, name="osc", tempdir=unzip) as osc:
        assert isinstance(osc, ct.NonlinearIOSystem)
        assert osc.name == "osc"
        assert osc.state_labels == ["x", "v"]       # Derivatives order
        assert osc.input_labels == ["F"]
        assert osc.output_labels == ["pos", "acc"]
        assert (osc.nstates, osc.ninputs, osc.noutputs) == (2, 1, 2)
        assert osc.state_vrs == (0, 2) and osc.derivative_vrs == (1, 3)
        assert osc.input_vrs == (4,) and osc.output_vrs == (5, 6)
        np.testing.assert_array_equal(osc.initial_state(), [1.0, 0.0])
        assert _folders(unzip) == [osc.unzipdir.name]
        assert "open" in repr(osc)
    assert osc.closed and osc.unzipdir is None


def test_initial_state_from_start_values_and_names(me_fmu, unzip):
    with FMUPlant(me_fmu, start_values={"x": 0.5, "v": -1.0},
                  tempdir=unzip) as osc:
        np.testing.assert_array_equal(osc.initial_state(), [0.5, -1.0])
        np.testing.assert_array_equal(osc.initial_state({"x": 3.0}),
                                      [3.0, -1.0])
        np.testing.assert_array_equal(osc.initial_state(), [0.5, -1.0])
        osc.set_initial_state({"v": 2.0})
        np.testing.assert_array_equal(osc.initial_state(), [0.5, 2.0])
        with pytest.raises(FMUError, match=r"\['y'\] are not states.*"
                                           r"\['x', 'v'\]"):
            osc.set_initial_state({"y": 1.0})
        with pytest.raises(FMUError, match="must be finite"):
            osc.initial_state({"x": np.nan})


def test_bad_start_values_are_refused_before_unzipping(me_fmu, unzip):
    with pytest.raises(FMUError) as info:
        FMUPlant(me_fmu, start_values={"kk": 1.0, "pos": 2.0, "k": "stiff"},
                 tempdir=unzip)
    msg = str(info.value)
    assert "'kk' is not a variable" in msg
    assert "'pos' (causality output" in msg
    assert "'k' is a Real variable" in msg
    assert "'fail_status'" in msg                    # lists what can be set
    assert _folders(unzip) == []


# ----------------------------------------------------- against oracles

def test_open_loop_matches_the_exact_solution(me_fmu, unzip):
    """Linear case (eps = 0), constant force: x(t) = e^{At} x0 + A^{-1}
    (e^{At} - I) B F0 exactly."""
    T = np.linspace(0.0, 10.0, 201)
    F0 = 0.7
    A = np.array([[0.0, 1.0], [-K, -C]])
    B = np.array([0.0, 1.0])
    x0 = np.array([1.0, 0.0])
    with FMUPlant(me_fmu, tempdir=unzip) as osc:
        r = ct.input_output_response(osc, T, F0 * np.ones_like(T), x0,
                                     solve_ivp_kwargs=SOLVER)
    X = np.array([scipy.linalg.expm(A * t) @ x0
                  + np.linalg.solve(A, (scipy.linalg.expm(A * t)
                                        - np.eye(2)) @ B * F0) for t in T]).T
    Y = np.vstack([X[0], -K * X[0] - C * X[1] + F0])
    assert scaled_error(r.states, X).max() < 5
    assert scaled_error(r.outputs, Y).max() < 5


def test_open_loop_matches_a_native_block(me_fmu, unzip):
    """Dual implementation: the FMU block and a native ct.nlsys of the same
    equations, same solver and input (nonlinear, time-varying force)."""
    T = np.linspace(0.0, 5.0, 501)
    F = 0.5 + np.sin(2.0 * T)
    native = ct.nlsys(lambda t, x, u, p: _f(x, u, eps=1.0)[0],
                      lambda t, x, u, p: _f(x, u, eps=1.0)[1],
                      inputs=["F"], states=["x", "v"], outputs=["pos", "acc"],
                      name="native")
    kw = dict(solve_ivp_kwargs=dict(method="RK45", rtol=RTOL, atol=ATOL))
    with FMUPlant(me_fmu, start_values={"eps": 1.0}, tempdir=unzip) as osc:
        r = ct.input_output_response(osc, T, F, [0.8, 0.3], **kw)
    n = ct.input_output_response(native, T, F, [0.8, 0.3], **kw)
    assert scaled_error(r.states, n.states).max() < 5
    assert scaled_error(r.outputs, n.outputs).max() < 5


def test_open_loop_matches_fmpy_simulate_fmu(me_fmu, unzip):
    """Nonlinear case (eps = 1): the block under python-control against
    fmpy's own simulate_fmu (CVode, rtol 1e-10) on the same FMU.

    The force steps from 0.2 to 1.0 at t = 2, and python-control simulates
    the two constant pieces one after the other.  (fmpy 0.3 holds Model
    Exchange inputs constant between communication points, whereas
    python-control interpolates them linearly: a piecewise-constant input
    is the one both apply the same way.)
    """
    start = {"eps": 1.0, "x": 0.8, "v": 0.3}
    t_step, F1, F2, t_end = 2.0, 0.2, 1.0, 5.0
    T1, T2 = np.linspace(0.0, t_step, 201), np.linspace(t_step, t_end, 301)
    with FMUPlant(me_fmu, start_values=start, tempdir=unzip) as osc:
        r1 = ct.input_output_response(osc, T1, F1, osc.initial_state(),
                                      solve_ivp_kwargs=SOLVER)
        r2 = ct.input_output_response(osc, T2, F2, r1.states[:, -1],
                                      solve_ivp_kwargs=SOLVER)
    signals = np.array([(0.0, F1), (t_step, F1), (t_step, F2), (t_end, F2)],
                       dtype=[("time", float), ("F", float)])
    ref = fmpy.simulate_fmu(str(me_fmu), fmi_type="ModelExchange",
                            start_values=start, input=signals,
                            stop_time=t_end, output_interval=0.01,
                            relative_tolerance=1e-10,
                            output=["x", "v", "pos", "acc"])
    k = np.flatnonzero(np.isclose(ref["time"], t_step))
    assert len(k) == 2                 # fmpy records before and after
    for r, seg in ((r1, ref[:k[0] + 1]), (r2, ref[k[1]:])):
        np.testing.assert_allclose(seg["time"], r.time, rtol=0, atol=1e-12)
        e_x = scaled_error(r.states, np.vstack([seg["x"], seg["v"]]))
        e_y = scaled_error(r.outputs, np.vstack([seg["pos"], seg["acc"]]))
        assert e_x.max() < 5, e_x.max()
        assert e_y.max() < 5, e_y.max()


def test_interconnect_closed_loop_matches_the_exact_solution(me_fmu, unzip):
    """The block inside `ct.interconnect`, under a native state feedback
    F = r - kp pos: the closed loop is linear, so expm is exact."""
    kp, r0 = 2.0, 0.3
    T = np.linspace(0.0, 8.0, 161)
    ctrl = ct.nlsys(None, lambda t, x, u, p: np.array([r0 - kp * u[0]]),
                    inputs=["pos"], outputs=["F"], name="ctrl")
    with FMUPlant(me_fmu, name="osc", tempdir=unzip) as osc:
        loop = ct.interconnect([osc, ctrl], inputs=[], outputs=["pos", "acc"])
        r = ct.input_output_response(loop, T, 0.0, osc.initial_state(),
                                     solve_ivp_kwargs=SOLVER)
    A = np.array([[0.0, 1.0], [-K - kp, -C]])
    b = np.array([0.0, r0])
    x0 = np.array([1.0, 0.0])
    X = np.array([scipy.linalg.expm(A * t) @ x0
                  + np.linalg.solve(A, (scipy.linalg.expm(A * t)
                                        - np.eye(2)) @ b) for t in T]).T
    assert scaled_error(r.states, X).max() < 5


def test_jacobians_are_the_exact_ones(me_fmu, unzip):
    x, u = np.array([0.7, -0.2]), np.array([0.4])
    k, c, eps = 3.0, 0.25, 1.5
    with FMUPlant(me_fmu, start_values={"k": k, "c": c, "eps": eps},
                  tempdir=unzip) as osc:
        assert osc.provides_directional_derivative
        A, B, Cm, D = osc.jacobians(0.3, x, u)
        dfdx0 = -k - 3 * eps * x[0] ** 2
        np.testing.assert_array_equal(A, [[0.0, 1.0], [dfdx0, -c]])
        np.testing.assert_array_equal(B, [[0.0], [1.0]])
        np.testing.assert_array_equal(Cm, [[1.0, 0.0], [dfdx0, -c]])
        np.testing.assert_array_equal(D, [[0.0], [1.0]])
        # the Jacobian call leaves the block's values pure
        np.testing.assert_array_equal(osc.dynamics(0.3, x, u),
                                      _f(x, u, k, c, eps)[0])
        # python-control's own linearize (forward differences) agrees
        lin = osc.linearize(x, u, t=0.3)
        for exact, fd in ((A, lin.A), (B, lin.B), (Cm, lin.C), (D, lin.D)):
            np.testing.assert_allclose(fd, exact, rtol=0, atol=1e-5)


def test_jacobians_none_without_directional_derivatives(build, tmp_path,
                                                        unzip):
    xml = build["xml"].replace('providesDirectionalDerivative="true"',
                               'providesDirectionalDerivative="false"')
    path = _zip(tmp_path / "nodd.fmu", _members(build, xml))
    with FMUPlant(path, tempdir=unzip) as osc:
        assert not osc.provides_directional_derivative
        assert osc.jacobians(0.0, [1.0, 0.0], [0.0]) is None


# --------------------------------------------------- purity, instances

def test_update_and_output_are_pure_in_t_x_u(me_fmu, unzip):
    """Scattered points, visited in a random order with repeats and with
    update and output interleaved, give the same values as a fresh block
    visiting each point once, and as the equations."""
    rng = np.random.default_rng(20240611)
    pts = [(float(t), rng.normal(size=2), rng.normal(size=1))
           for t in rng.uniform(0, 10, size=25)]
    pts.append((pts[0][0], pts[1][1], pts[2][2]))      # mixed repeats
    start = {"eps": 0.5}
    with FMUPlant(me_fmu, start_values=start, tempdir=unzip) as a, \
            FMUPlant(me_fmu, start_values=start, tempdir=unzip) as b:
        order = rng.integers(0, len(pts), size=200)
        seen = {}
        for n, i in enumerate(order):
            t, x, u = pts[i]
            if n % 3 == 0:
                val = (a._out(t, x, u), a._rhs(t, x, u))
            elif n % 3 == 1:
                val = (a.output(t, list(x), list(u)),
                       a.dynamics(t, x, u))
            else:
                val = (a._out(t, x, u), a.updfcn(t, x, u, {}))
            if i in seen:
                for v, w in zip(val, seen[i]):
                    np.testing.assert_array_equal(v, w)
            seen[i] = tuple(v.copy() for v in val)
            val[0][:] = np.nan           # results are copies: the cache
            val[1][:] = np.nan           # cannot be corrupted by a caller
        for i, (t, x, u) in enumerate(pts):
            if i not in seen:
                continue
            y, dx = b.outfcn(t, x, u, {}), b.updfcn(t, x, u, {})
            ref_dx, ref_y = _f(x, u, eps=0.5)
            np.testing.assert_array_equal(dx, ref_dx)
            np.testing.assert_array_equal(y, ref_y)
            np.testing.assert_array_equal(a._rhs(t, x, u), dx)
            np.testing.assert_array_equal(a._out(t, x, u), y)


def test_two_blocks_of_one_fmu_share_nothing(me_fmu, unzip):
    x, u = np.array([0.5, 0.1]), np.array([0.2])
    p = FMUPlant(me_fmu, name="p", start_values={"k": 4.0}, tempdir=unzip)
    q = FMUPlant(me_fmu, name="q", start_values={"k": 9.0}, tempdir=unzip)
    try:
        assert p.unzipdir != q.unzipdir
        assert len(_folders(unzip)) == 2
        assert p._fmu.dll._handle != q._fmu.dll._handle   # two library copies
        for _ in range(3):                              # interleaved calls
            np.testing.assert_array_equal(p._rhs(0.0, x, u),
                                          _f(x, u, k=4.0)[0])
            np.testing.assert_array_equal(q._rhs(0.0, x, u),
                                          _f(x, u, k=9.0)[0])
        p.set_initial_state({"x": 5.0})
        assert q.initial_state()[0] == 1.0
        p.close()
        np.testing.assert_array_equal(q._out(1.0, x, u), _f(x, u, k=9.0)[1])
        assert _folders(unzip) == [q.unzipdir.name]
    finally:
        for b in (p, q):
            if not b.closed:
                b.close()


def test_copy_opens_an_independent_block(me_fmu, unzip):
    """python-control's interconnect (and Network.closed_loop(replace=))
    copy systems: a copy is a new instance with its own folder."""
    with FMUPlant(me_fmu, name="osc", start_values={"c": 1.0},
                  tempdir=unzip) as osc:
        osc.set_initial_state({"v": 0.5})
        dup = osc.copy("osc2")
        deep = copy.deepcopy(osc)
        try:
            assert dup.name == "osc2" and deep.name == "osc"
            assert len({osc.unzipdir, dup.unzipdir, deep.unzipdir}) == 3
            np.testing.assert_array_equal(dup.initial_state(), [1.0, 0.5])
            x, u = np.array([0.1, 0.2]), np.array([0.3])
            np.testing.assert_array_equal(dup._rhs(0, x, u),
                                          _f(x, u, c=1.0)[0])
        finally:
            dup.close()
            deep.close()
        assert not osc.closed


# ------------------------------------------------------------ bad FMUs

def test_missing_file(tmp_path, unzip):
    with pytest.raises(FMUError, match=r"nope\.fmu'.*no such file"):
        FMUPlant(tmp_path / "nope.fmu", tempdir=unzip)


def test_not_a_zip(tmp_path, unzip):
    path = tmp_path / "text.fmu"
    path.write_text("this is not an FMU\n")
    with pytest.raises(FMUError, match=r"text\.fmu'.*is not a zip archive"):
        FMUPlant(path, tempdir=unzip)


def test_zip_without_model_description(build, tmp_path, unzip):
    members = _members(build)
    del members["modelDescription.xml"]
    path = _zip(tmp_path / "nomd.fmu", members)
    with pytest.raises(FMUError, match=r"nomd\.fmu'.*no modelDescription"
                                       r"\.xml.*binaries/"):
        FMUPlant(path, tempdir=unzip)


FMI1_XML = f"""<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="1.0" modelName="oscillator"
  modelIdentifier="oscillator" guid="{GUID}" numberOfContinuousStates="2"
  numberOfEventIndicators="0">
  <ModelVariables/>
</fmiModelDescription>
"""

FMI3_XML = f"""<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0" modelName="oscillator"
  instantiationToken="{GUID}">
  <ModelExchange modelIdentifier="oscillator"/>
  <ModelVariables/>
</fmiModelDescription>
"""


@pytest.mark.parametrize("xml, name", [(FMI1_XML, "FMI 1.0"),
                                       (FMI3_XML, "FMI 3.0")],
                         ids=["fmi1", "fmi3"])
def test_other_fmi_versions_are_refused(build, tmp_path, unzip, xml, name):
    path = _zip(tmp_path / "other.fmu", _members(build, xml))
    with pytest.raises(FMUError) as info:
        FMUPlant(path, tempdir=unzip)
    msg = str(info.value)
    assert "other.fmu" in msg and f"is {name}" in msg
    assert "supported versions: 2.0" in msg
    assert "Export the model as an FMI 2.0 FMU" in msg


def test_no_binary_for_this_platform(build, tmp_path, unzip):
    members = _members(build, binaries=False)
    members["binaries/win64/oscillator.dll"] = b"MZ not really a dll"
    path = _zip(tmp_path / "windows.fmu", members)
    with pytest.raises(FMUError) as info:
        FMUPlant(path, tempdir=unzip)
    msg = str(info.value)
    assert "windows.fmu" in msg
    assert f"no binary for this platform ({PLATFORM})" in msg
    assert f"expected binaries/{PLATFORM}/oscillator.so" in msg
    assert "binaries found: binaries/win64/oscillator.dll" in msg
    assert "fmpy compile" in msg                  # it ships sources/


def test_co_simulation_only_fmu_is_refused(cs_fmu, unzip):
    with pytest.raises(FMUError) as info:
        FMUPlant(cs_fmu, tempdir=unzip)
    msg = str(info.value)
    assert "oscillator_cs.fmu" in msg
    assert "no Model Exchange interface" in msg
    assert "masndo.fmu.FMUSlave(path, dt=h)" in msg
    # it is a genuine Co-Simulation FMU, refused for what it is not
    assert check_fmu(cs_fmu, "CoSimulation").coSimulation is not None
    res = fmpy.simulate_fmu(str(cs_fmu), fmi_type="CoSimulation",
                            stop_time=1.0, output_interval=0.01)
    x1 = scipy.linalg.expm(np.array([[0.0, 1.0], [-K, -C]]))[0, 0]
    assert abs(res["pos"][-1] - x1) < 1e-6


def test_binary_that_does_not_load(build, tmp_path, unzip):
    members = _members(build)
    members[f"binaries/{PLATFORM}/oscillator.so"] = b"\x7fELF broken"
    path = _zip(tmp_path / "broken.fmu", members)
    with pytest.raises(FMUError, match=r"broken\.fmu'.*could not be loaded"):
        FMUPlant(path, tempdir=unzip)


@pytest.mark.parametrize("code, status", [(3, "fmi2Error"),
                                          (4, "fmi2Fatal")])
def test_fmi_call_failing_during_simulation(me_fmu, unzip, code, status):
    """Past t_fail the hand-written FMU logs a message and returns
    fmi2Error (or fmi2Fatal) from fmi2GetDerivatives."""
    t_fail = 0.5
    bystander = FMUPlant(me_fmu, name="bystander", tempdir=unzip)
    osc = FMUPlant(me_fmu, name="osc", tempdir=unzip,
                   start_values={"t_fail": t_fail, "fail_status": code})
    folder = osc.unzipdir
    T = np.linspace(0.0, 1.0, 11)
    with pytest.raises(FMICallError) as info:
        with osc:
            ct.input_output_response(osc, T, 0.0, osc.initial_state(),
                                     solve_ivp_kwargs=SOLVER)
    err = info.value
    assert isinstance(err, RuntimeError)
    assert err.function == "fmi2GetDerivatives"
    assert err.status == status
    assert t_fail < err.time <= T[-1]
    assert len(err.log) == 1
    assert f"injected fault: t = {err.time:g} is past t_fail = 0.5" \
        in err.log[0]
    assert status in err.log[0]
    msg = str(err)
    assert "fmi2GetDerivatives returned " + status in msg
    assert "'osc'" in msg and "injected fault" in msg
    # released: instance freed (fatal: library unloaded), folder removed
    assert osc.closed and not folder.exists()
    assert _folders(unzip) == [bystander.unzipdir.name]
    with pytest.raises(FMUError, match="was released after "
                                       "fmi2GetDerivatives returned"):
        osc.dynamics(0.0, [1.0, 0.0], [0.0])
    osc.close()                # no-op after an error (does not mask it)
    # the other block's log and instance are untouched
    assert bystander.log == []
    np.testing.assert_array_equal(
        bystander.dynamics(0.9, [1.0, 0.0], [0.0]),
        _f([1.0, 0.0], [0.0])[0])
    bystander.close()


def test_fmi_discard_keeps_the_instance(me_fmu, unzip):
    """fmi2Discard raises FMICallError too, but FMI 2.0 leaves the
    instance usable, so the block stays open."""
    with FMUPlant(me_fmu, name="osc", tempdir=unzip,
                  start_values={"t_fail": 0.5, "fail_status": 2}) as osc:
        with pytest.raises(FMICallError) as info:
            osc.dynamics(0.6, [1.0, 0.0], [0.0])
        assert info.value.status == "fmi2Discard"
        assert info.value.time == 0.6
        assert "still usable" in str(info.value)
        assert not osc.closed and osc.unzipdir.is_dir()
        np.testing.assert_array_equal(osc.dynamics(0.4, [1.0, 0.0], [0.0]),
                                      _f([1.0, 0.0], [0.0])[0])


def test_closing_twice_is_refused(me_fmu, unzip):
    osc = FMUPlant(me_fmu, name="osc", tempdir=unzip)
    folder = osc.unzipdir
    assert folder.is_dir()
    osc.close()
    assert osc.closed and not folder.exists() and _folders(unzip) == []
    with pytest.raises(FMUError, match="'osc'.*already closed"):
        osc.close()
    with pytest.raises(FMUError, match="'osc'.*is closed; cannot evaluate"):
        osc.output(0.0, [1.0, 0.0], [0.0])
    # leaving a with-block after an explicit close does not raise
    with FMUPlant(me_fmu, tempdir=unzip) as other:
        other.close()
    assert other.closed


def test_garbage_collected_block_leaves_no_folder(me_fmu, unzip):
    """The weakref.finalize safety net (not a substitute for close())."""
    import gc
    osc = FMUPlant(me_fmu, tempdir=unzip)
    folder = osc.unzipdir
    del osc
    gc.collect()
    assert not folder.exists()


# ---------------------------------------------------------- work budget

def test_fmi_work_per_right_hand_side(me_fmu, unzip):
    """A regression guard on the cache: in a closed loop, one
    fmi2GetDerivatives per distinct right-hand side and at most two
    fmi2GetReal per right-hand side (python-control's static-I/O loop
    calls the output function several times with the same arguments)."""
    ctrl = ct.nlsys(None, lambda t, x, u, p: np.array([-2.0 * u[0]]),
                    inputs=["pos"], outputs=["F"], name="ctrl")
    with FMUPlant(me_fmu, name="osc", tempdir=unzip) as osc:
        calls = {"der": 0, "real": 0, "out": 0}
        get_der, get_real, out = osc._get_derivatives, osc._get_real, osc._out

        def counting(key, f):
            def g(*a):
                calls[key] += 1
                return f(*a)
            return g
        osc._get_derivatives = counting("der", get_der)
        osc._get_real = counting("real", get_real)
        osc._out = counting("out", out)
        loop = ct.interconnect([osc, ctrl], inputs=[],
                               outputs=["pos", "acc"])
        nfev = [0]
        rhs = loop._rhs

        def counting_rhs(t, x, u):
            nfev[0] += 1
            return rhs(t, x, u)
        loop._rhs = counting_rhs
        T = np.linspace(0.0, 5.0, 51)
        ct.input_output_response(loop, T, 0.0, osc.initial_state(),
                                 solve_ivp_kwargs=SOLVER)
    # python-control evaluates the loop's outputs at nfev right-hand sides
    # and len(T) + 1 output points, each a static-I/O loop of 3 cycles here
    # (the plant's input is 0, then the controller's value, then settled)
    evaluations = nfev[0] + len(T) + 1
    assert calls["out"] == 3 * evaluations     # what python-control asks
    assert calls["real"] <= 2 * evaluations    # what reaches the FMU
    assert calls["der"] <= nfev[0]


# ------------------------------------- Co-Simulation through FMUSlave

CS_H = 0.01                      # communication step of the CS tests
CS_TIMES = np.arange(201) * CS_H
# nonlinear, off rest; the input's start value is F(0), since the block
# reports the outputs of the last step (at t = 0: of initialisation), and
# acc reads F directly
CS_PARAMS = {"eps": 0.5, "x": 0.8, "v": -0.3, "F": 0.2}


def _cs_input(times=CS_TIMES):
    return np.atleast_2d(0.6 * np.sin(1.7 * times) + 0.2)


def test_cs_slave_matches_fmpy_simulate_fmu(cs_fmu, unzip):
    """The hand-written Co-Simulation FMU gives the same trajectory through
    the discrete block as through fmpy's own Co-Simulation driver with the
    same communication step and the same held input."""
    from masndo.fmu import FMUSlave
    F = _cs_input()
    with FMUSlave(cs_fmu, CS_H, "osc", start_values=CS_PARAMS,
                  tempdir=unzip) as osc:
        assert ct.isdtime(osc, strict=True) and osc.dt == CS_H
        assert list(osc.input_labels) == ["F"]
        Y = ct.input_output_response(osc, CS_TIMES, F,
                                     osc.initial_state()).outputs
        names = list(osc.output_labels)
    signals = np.zeros(len(CS_TIMES), dtype=[("time", float), ("F", float)])
    signals["time"], signals["F"] = CS_TIMES, F[0]
    res = fmpy.simulate_fmu(str(cs_fmu), fmi_type="CoSimulation",
                            stop_time=CS_TIMES[-1], output_interval=CS_H,
                            input=signals, start_values=CS_PARAMS,
                            output=names)
    assert np.array_equal(res["time"], CS_TIMES)
    Y_ref = np.vstack([res[n] for n in names])
    assert np.max(np.abs(Y - Y_ref)) <= 1e-12
    assert np.ptp(Y[names.index("pos")]) > 0.5        # it moves


def test_cs_slave_matches_rk4_written_here(cs_fmu, unzip):
    """Against the oscillator's equations (`_f`) under RK4 with the FMU's
    n_sub = 10 sub-steps per communication step, input held."""
    from masndo.fmu import FMUSlave
    F = _cs_input()
    with FMUSlave(cs_fmu, CS_H, "osc", start_values=CS_PARAMS,
                  tempdir=unzip) as osc:
        Y = ct.input_output_response(osc, CS_TIMES, F,
                                     osc.initial_state()).outputs
        names = list(osc.output_labels)
    eps, sub = CS_PARAMS["eps"], CS_H / 10
    x = np.array([CS_PARAMS["x"], CS_PARAMS["v"]])
    want = np.zeros((2, len(CS_TIMES)))
    u_prev = F[:, 0]                 # the acc output reads the held input
    for k in range(len(CS_TIMES)):
        y = _f(x, u_prev, eps=eps)[1]
        want[:, k] = [y[0], y[1]]
        u = F[:, k]
        for _ in range(10):
            k1 = _f(x, u, eps=eps)[0]
            k2 = _f(x + 0.5 * sub * k1, u, eps=eps)[0]
            k3 = _f(x + 0.5 * sub * k2, u, eps=eps)[0]
            k4 = _f(x + sub * k3, u, eps=eps)[0]
            x = x + sub / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        u_prev = u
    got = np.vstack([Y[names.index("pos")], Y[names.index("acc")]])
    assert np.max(np.abs(got - want)) <= 1e-12


def test_cs_slave_without_fmu_state_reinstantiates(cs_fmu, unzip):
    """This FMU cannot save its state (canGetAndSetFMUstate false): the
    block resets by re-instantiating, so a second simulation is identical,
    and asking the outputs again does not advance the FMU."""
    from masndo.fmu import FMUSlave
    F = _cs_input(CS_TIMES[:51])
    with FMUSlave(cs_fmu, CS_H, "osc", start_values=CS_PARAMS,
                  tempdir=unzip) as osc:
        assert osc.reset_method == "instantiate"
        x0 = osc.initial_state()
        first = ct.input_output_response(osc, CS_TIMES[:51], F, x0).outputs
        xk = ct.input_output_response(osc, CS_TIMES[:51], F, x0).states[:, -1]
        y1 = osc.output(CS_TIMES[50], xk, F[:, 50])
        y2 = osc.output(CS_TIMES[50], xk, F[:, 50])
        second = ct.input_output_response(osc, CS_TIMES[:51], F, x0).outputs
    assert np.array_equal(first, second)
    assert np.array_equal(y1, y2) and np.array_equal(y1, first[:, 50])
