"""The Co-Simulation FMU block (`masndo.fmu.cosim_block.FMUSlave`).

The FMU is the paper's plant exported once for the module by
`masndo.fmu.export_fmu` (RK4 sub-step ``cs_step = 1e-3``); the variants the
refusals need are copies of its zip with ``modelDescription.xml`` edited.

Oracles, for a zero-order-hold input sequence ``U[:, k]`` held over
``[t_k, t_k + h)`` with ``h = 5 ms = 5 cs_step``:

- fmpy's own driver, ``fmpy.simulate_fmu(fmi_type='CoSimulation',
  output_interval=h, input=...)``, on the same FMU: the same binary, the
  same RK4 sub-steps, the same communication points, so the trajectories
  agree to rounding (bound 1e-12; measured 0, bit for bit).  The input
  table has one row per sample time: fmpy interpolates at the
  communication points, where the weights are exactly 0 and 1.
- The native model (`CompiledModel.rhs`, lambdified from the same SymPy
  definition) integrated here in numpy with classical RK4, five sub-steps
  of 1 ms per sample: the same method in other floating-point code (bound
  1e-10; measured 2e-16, while one RK4 step per sample instead of five
  differs by 2e-12, which the test checks it would notice).

The outputs are read after each step, so an output that depends on an input
(``Dq[l] = DeltaF^q(x) + d^q``) carries the input of the previous sample, in
both oracles; at t_0 the inputs are their start values, which the tests set
to ``U[:, 0]`` as fmpy's initialization does.

Every test opens its blocks in a per-test folder that must be empty at the
end (no unzip folder left behind, after errors too).
"""

import numpy as np
import pytest
import control as ct
import fmpy

from masndo.errors import FMUError, FMICallError
from masndo.fmu.archive import UNZIP_PREFIX
from masndo.fmu.cosim_block import FMUSlave
from masndo.fmu.export import export_fmu
from masndo.models import get_model

from helpers import unzip_folders as _folders

CS_STEP = 1e-3                      # the exported FMU's RK4 sub-step (s)
H = 5 * CS_STEP                     # the communication step (s)
N = 200                             # samples: 1 s
TIMES = np.arange(N + 1) * H
INPUTS = ["u[0]", "u[1]", "d1[0]", "d1[1]", "d2[0]", "d2[1]"]
X_START = {"x1[0]": 0.3, "x2[1]": -0.2}
FMPY_TOL = 1e-12                    # same binary, same steps
RK4_TOL = 1e-10                     # same method, numpy


def _signals(phase=0.0, times=TIMES):
    """A held input sequence, shape (6, len(times)): sinusoids."""
    k = np.arange(len(INPUTS))[:, None]
    return 0.5 * np.sin((1.0 + k) * 2.0 * times[None, :] + k + phase)


U1 = _signals()
U2 = _signals(phase=1.0)


def _start(U):
    """Start values: the initial state and, as fmpy does, u(t_0)."""
    return {**X_START, **{n: float(U[i, 0]) for i, n in enumerate(INPUTS)}}


# --------------------------------------------------------------- fixtures

@pytest.fixture(scope="module")
def fmu_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("cosim")


@pytest.fixture(scope="module")
def paper_fmu(fmu_dir):
    """The paper's plant, exported once (ME + CS, cs_step = 1 ms)."""
    return export_fmu("paper", fmu_dir / "paper.fmu", cs_step=CS_STEP)


@pytest.fixture(scope="module")
def fixed_step_fmu(paper_fmu, fmu_dir, fmu_variant):
    """Declares a fixed step of 2 ms it cannot vary."""
    def edit(root):
        root.find("CoSimulation").set(
            "canHandleVariableCommunicationStepSize", "false")
        root.find("DefaultExperiment").set("stepSize", "0.002")
    return fmu_variant(paper_fmu, fmu_dir / "fixed_step.fmu", edit)


@pytest.fixture(scope="module")
def me_only_fmu(paper_fmu, fmu_dir, fmu_variant):
    """The <CoSimulation> element removed: Model Exchange only."""
    def edit(root):
        root.remove(root.find("CoSimulation"))
    return fmu_variant(paper_fmu, fmu_dir / "me_only.fmu", edit)


@pytest.fixture(scope="module")
def no_state_fmu(paper_fmu, fmu_dir, fmu_variant):
    """Co-Simulation without fmi2Get/SetFMUstate (canGetAndSetFMUstate
    false): the block must re-instantiate."""
    def edit(root):
        root.find("CoSimulation").set("canGetAndSetFMUstate", "false")
    return fmu_variant(paper_fmu, fmu_dir / "no_state.fmu", edit)


def _response(block, U, times=TIMES):
    return ct.input_output_response(block, times, U,
                                    block.initial_state()).outputs


# ---------------------------------------------------------------- oracles

def _fmpy_outputs(path, U, names, times=TIMES, h=H):
    signals = np.zeros(len(times), dtype=[("time", float)]
                       + [(n, float) for n in INPUTS])
    signals["time"] = times
    for i, n in enumerate(INPUTS):
        signals[n] = U[i]
    res = fmpy.simulate_fmu(str(path), fmi_type="CoSimulation",
                            start_time=times[0], stop_time=times[-1],
                            output_interval=h, input=signals,
                            start_values=X_START, output=list(names))
    assert np.array_equal(res["time"], times)
    return np.vstack([res[n] for n in names])


def _rk4_outputs(U, h=H, sub=CS_STEP, x0=X_START, gain=None):
    """The native paper plant under held inputs, RK4 with sub-step `sub`
    written out here; outputs ``[x, DeltaF(x) + d_prev]`` as the FMU's.
    With `gain`, ``u_k = -gain @ x_k`` (closed loop) replaces ``U[:2]``."""
    model = get_model("paper")
    cm = model.compile()
    n, m, s = model.n, model.m, model.s
    names = [f"x{q}[{l}]" for q in range(1, n + 1) for l in range(m)]
    x = np.array([x0.get(v, 0.0) for v in names])
    steps = int(round(h / sub))

    def f(x, u, d):
        return cm.rhs(x, u, d)

    def out(x, d):
        D = np.concatenate([cm.DeltaF(q, x[:q * m])
                            for q in range(1, n + 1)]) + d
        return np.concatenate([x, D])

    d_prev = U[s:, 0]
    Y = np.zeros((2 * n * m, U.shape[1]))
    for k in range(U.shape[1]):
        Y[:, k] = out(x, d_prev)
        u = U[:s, k] if gain is None else -gain @ x
        d = U[s:, k]
        for _ in range(steps):                    # classical RK4
            k1 = f(x, u, d)
            k2 = f(x + 0.5 * sub * k1, u, d)
            k3 = f(x + 0.5 * sub * k2, u, d)
            k4 = f(x + sub * k3, u, d)
            x = x + sub / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        d_prev = d
    return Y


# ----------------------------------------------------------- trajectories

def test_matches_fmpy_simulate_fmu(paper_fmu, unzip):
    with FMUSlave(paper_fmu, H, "p", start_values=_start(U1),
                  tempdir=unzip) as p:
        Y = _response(p, U1)
        names = p.output_labels
    Y_ref = _fmpy_outputs(paper_fmu, U1, names)
    assert Y.shape == (8, N + 1)
    assert np.max(np.abs(Y - Y_ref)) <= FMPY_TOL
    assert np.ptp(Y[:4], axis=1).min() > 0.05     # a trajectory that moves


def test_matches_native_rk4(paper_fmu, unzip):
    with FMUSlave(paper_fmu, H, "p", start_values=_start(U1),
                  tempdir=unzip) as p:
        Y = _response(p, U1)
        assert p.n_steps == N + 1      # python-control updates at T[-1] too
    Y_ref = _rk4_outputs(U1)
    err = np.max(np.abs(Y - Y_ref))
    assert err <= RK4_TOL
    # The comparison tells sub-steps apart: one RK4 step per sample instead
    # of five moves the trajectory by far more than the error found.
    other = np.max(np.abs(_rk4_outputs(U1, sub=H) - Y_ref))
    assert other > 100 * err


def test_closed_loop_in_interconnect(paper_fmu, unzip):
    """In an interconnect, which evaluates each block's outputs several
    times per sample, with a sampled state feedback u_k = -K x_k."""
    K = np.array([[2.0, 0.0, 1.5, 0.0], [0.0, 2.0, 0.0, 1.5]])
    with FMUSlave(paper_fmu, H, "p", start_values=_start(U1),
                  tempdir=unzip) as p:
        ctrl = ct.nlsys(None, lambda t, x, u, params: -K @ u, name="k",
                        inputs=["x1[0]", "x1[1]", "x2[0]", "x2[1]"],
                        outputs=["u[0]", "u[1]"], dt=H)
        loop = ct.interconnect(
            [p, ctrl], inplist=[f"p.{n}" for n in INPUTS[2:]],
            inputs=INPUTS[2:], outlist=[f"p.{n}" for n in p.output_labels],
            outputs=list(p.output_labels), dt=H)
        calls = {"out": 0}
        outfcn = p.outfcn

        def counting(*args):
            calls["out"] += 1
            return outfcn(*args)
        p.outfcn = counting
        try:
            Y = ct.input_output_response(loop, TIMES, U1[2:],
                                         p.initial_state()).outputs
        finally:
            p.outfcn = outfcn
        assert p.n_steps == N + 1
        assert calls["out"] >= 2 * (N + 1)       # asked several times
    Y_ref = _rk4_outputs(U1, gain=K)
    assert np.max(np.abs(Y - Y_ref)) <= RK4_TOL


# ----------------------------------------------------- the calling pattern

def test_repeated_output_calls_do_not_advance(paper_fmu, unzip):
    with FMUSlave(paper_fmu, H, "p", start_values=_start(U1),
                  tempdir=unzip) as p:
        plain = _response(p, U1)
        p.reset()
        x = p.initial_state()
        ys = []
        for k, t in enumerate(TIMES):
            before = (p.step_index, p.fmu_time, p.n_steps)
            y = [p.output(t, x, U1[:, k]) for _ in range(5)]
            y.append(p.output(t, x, np.zeros(6)))   # other inputs: same y
            assert (p.step_index, p.fmu_time, p.n_steps) == before
            assert p.step_index == k and p.fmu_time == TIMES[k]
            assert all(np.array_equal(yi, y[0]) for yi in y)
            assert np.array_equal(p.read_outputs(), y[0])  # the FMU's own
            ys.append(y[0])
            x = p.dynamics(t, x, U1[:, k])
        assert np.array_equal(np.array(ys).T, plain)


def test_repeated_update_returns_the_same_step(paper_fmu, unzip):
    with FMUSlave(paper_fmu, H, "p", tempdir=unzip) as p:
        x0, u = p.initial_state(), U1[:, 0]
        x1 = p.dynamics(0.0, x0, u)
        again = p.dynamics(0.0, x0, u)
        assert np.array_equal(x1, again) and p.n_steps == 1
        assert np.array_equal(p.dynamics(H, x1, u), p.dynamics(H, x1, u))
        assert p.n_steps == 2


def test_split_horizon_gives_the_same_trajectory(paper_fmu, unzip):
    """Simulating [t_0, t_100] then [t_100, t_N] from the state reached
    equals one run: python-control's last update of the first part (at
    t_100) is the first of the second, which the block recognises."""
    with FMUSlave(paper_fmu, H, "p", start_values=_start(U1),
                  tempdir=unzip) as p:
        whole = _response(p, U1)
        first = ct.input_output_response(p, TIMES[:101], U1[:, :101],
                                         p.initial_state())
        steps = p.n_steps
        second = ct.input_output_response(p, TIMES[100:], U1[:, 100:],
                                          first.states[:, -1])
        assert p.n_steps == steps + N - 100      # t_100 not stepped twice
        assert p.n_resets == 1
    joined = np.hstack([first.outputs, second.outputs[:, 1:]])
    assert np.array_equal(joined, whole)


@pytest.mark.parametrize("reset", ["state", "instantiate"])
def test_second_simulation_identical(paper_fmu, unzip, reset):
    with FMUSlave(paper_fmu, H, "p", start_values=_start(U1),
                  tempdir=unzip, reset=reset) as p:
        assert p.reset_method == reset
        first = _response(p, U1)
        other = _response(p, U2)        # different inputs in between
        second = _response(p, U1)
        third = _response(p, U1)
        assert p.n_resets == 3
        assert p.n_steps == 4 * (N + 1)
    assert not np.array_equal(first, other)
    assert np.array_equal(first, second) and np.array_equal(first, third)
    assert np.max(np.abs(first - _rk4_outputs(U1))) <= RK4_TOL


def test_reset_without_fmu_state(no_state_fmu, paper_fmu, unzip):
    """An FMU without fmi2Get/SetFMUstate: 'auto' re-instantiates;
    reset='state' is refused before anything is extracted."""
    with pytest.raises(FMUError, match="canGetAndSetFMUstate") as info:
        FMUSlave(no_state_fmu, H, reset="state", tempdir=unzip)
    assert "reset='instantiate'" in str(info.value)
    assert _folders(unzip) == []
    with FMUSlave(no_state_fmu, H, "p", start_values=_start(U1),
                  tempdir=unzip) as p:
        assert p.reset_method == "instantiate"
        first, second = _response(p, U1), _response(p, U1)
        assert p.n_resets == 1
    assert np.array_equal(first, second)
    with FMUSlave(paper_fmu, H, "p", start_values=_start(U1),
                  tempdir=unzip) as q:
        assert q.reset_method == "state"
        assert np.array_equal(_response(q, U1), first)


def test_out_of_order_updates_refused(paper_fmu, unzip):
    with FMUSlave(paper_fmu, H, "p", tempdir=unzip) as p:
        x, u = p.initial_state(), U1[:, 0]
        with pytest.raises(FMUError, match="initial_state"):
            p.dynamics(0.0, x + 1.0, u)               # X0 not the FMU's
        for k in range(5):
            x = p.dynamics(TIMES[k], x, u)
        with pytest.raises(FMUError, match=r"step 2\) but the FMU is at"):
            p.dynamics(TIMES[2], x, u)                # backwards, not t_0
        with pytest.raises(FMUError, match="step 7"):
            p.dynamics(TIMES[7], x, u)                # a sample skipped
        with pytest.raises(FMUError, match="not a sample time"):
            p.dynamics(TIMES[5] + 0.3 * H, x, u)
        with pytest.raises(FMUError, match="cannot be set"):
            p.dynamics(TIMES[5], x * 1.01, u)         # not the FMU's state
        assert p.step_index == 5 and p.n_steps == 5   # nothing stepped
        p.dynamics(TIMES[5], x, u)                    # in order: fine
        p.dynamics(0.0, p.initial_state(), u)         # t_0: reset
        assert p.step_index == 1 and p.n_resets == 1


def test_two_blocks_of_one_fmu_are_independent(paper_fmu, unzip):
    a = FMUSlave(paper_fmu, H, "a", start_values=_start(U1), tempdir=unzip)
    b = FMUSlave(paper_fmu, H, "b", start_values=_start(U2), tempdir=unzip)
    c = a.copy("c")
    try:
        assert len({a.unzipdir, b.unzipdir, c.unzipdir}) == 3
        assert len(_folders(unzip)) == 3
        xa, xb, xc = a.initial_state(), b.initial_state(), c.initial_state()
        ya, yb, yc = [], [], []
        for k, t in enumerate(TIMES):                 # interleaved
            ya.append(xa)
            yb.append(xb)
            yc.append(xc)
            xa = a.dynamics(t, xa, U1[:, k])
            xb = b.dynamics(t, xb, U2[:, k])
            xc = c.dynamics(t, xc, U1[:, k])
    finally:
        a.close()
        b.close()
        c.close()
    ya, yb, yc = np.array(ya).T, np.array(yb).T, np.array(yc).T
    assert np.max(np.abs(ya - _rk4_outputs(U1))) <= RK4_TOL
    assert np.max(np.abs(yb - _rk4_outputs(U2))) <= RK4_TOL
    assert np.array_equal(yc, ya)         # the copy: same file and options
    assert _folders(unzip) == []


# ---------------------------------------------------------------- refusals

def test_step_not_a_multiple_of_the_fixed_step_refused(fixed_step_fmu,
                                                       unzip):
    with pytest.raises(FMUError) as info:
        FMUSlave(fixed_step_fmu, 0.005, tempdir=unzip)
    msg = str(info.value)
    for part in ("not a multiple", "0.002", "stepSize",
                 'canHandleVariableCommunicationStepSize="false"',
                 "dt=0.004", "dt=0.006"):
        assert part in msg, (part, msg)
    assert _folders(unzip) == []
    with pytest.raises(FMUError, match="dt=0.002"):
        FMUSlave(fixed_step_fmu, 0.001, tempdir=unzip)     # shorter
    h = 0.004                                              # 2 x 2 ms: fine
    T = np.arange(101) * h
    U = _signals(times=T)
    with FMUSlave(fixed_step_fmu, h, start_values=_start(U),
                  tempdir=unzip) as p:
        assert p.fixed_step == 0.002
        Y = _response(p, U, T)
    assert np.max(np.abs(Y - _rk4_outputs(U, h=h))) <= RK4_TOL


@pytest.mark.parametrize("dt", [0.0, -H, float("nan"), float("inf"), True,
                                "5 ms", None])
def test_bad_step_refused(paper_fmu, unzip, dt):
    with pytest.raises(FMUError, match="`dt`.*finite number > 0"):
        FMUSlave(paper_fmu, dt, tempdir=unzip)
    assert _folders(unzip) == []


def test_model_exchange_only_refused(me_only_fmu, unzip):
    with pytest.raises(FMUError) as info:
        FMUSlave(me_only_fmu, H, tempdir=unzip)
    msg = str(info.value)
    assert "Model Exchange" in msg and "FMUPlant" in msg, msg
    assert _folders(unzip) == []


def test_bad_reset_and_start_values_refused(paper_fmu, unzip):
    with pytest.raises(FMUError, match="`reset` must be one of"):
        FMUSlave(paper_fmu, H, reset="restore", tempdir=unzip)
    with pytest.raises(FMUError, match="'x9' is not a variable"):
        FMUSlave(paper_fmu, H, start_values={"x9": 1.0}, tempdir=unzip)
    assert _folders(unzip) == []


# --------------------------------------------------------------- lifecycle

def test_close_twice_and_no_folder_left(paper_fmu, unzip):
    before = _folders(unzip)
    p = FMUSlave(paper_fmu, H, "p", tempdir=unzip)
    assert len(_folders(unzip)) == len(before) + 1
    assert p.unzipdir.name.startswith(UNZIP_PREFIX)
    _response(p, U1[:, :11], TIMES[:11])
    p.close()
    assert p.closed and p.unzipdir is None
    assert _folders(unzip) == before
    with pytest.raises(FMUError, match="already closed"):
        p.close()
    with pytest.raises(FMUError, match="is closed; cannot step"):
        p.dynamics(0.0, p.initial_state(), U1[:, 0])
    with pytest.raises(FMUError, match="is closed"):
        p.reset()
    with FMUSlave(paper_fmu, H, tempdir=unzip) as q:
        assert len(_folders(unzip)) == len(before) + 1
    assert q.closed and _folders(unzip) == before


def test_fmi_errors_release_everything(paper_fmu, unzip):
    """An FMI call that fails raises FMICallError with its function, status
    and log, and leaves no folder (at initialization and mid-run)."""
    with pytest.raises(FMICallError) as info:
        FMUSlave(paper_fmu, H, start_values={"cs_step": -1.0},
                 tempdir=unzip)
    assert info.value.function == "fmi2SetReal"
    assert info.value.status == "fmi2Error"
    assert any("cs_step" in line for line in info.value.log)
    assert _folders(unzip) == []

    p = FMUSlave(paper_fmu, H, "p", tempdir=unzip)
    x = p.dynamics(0.0, p.initial_state(), U1[:, 0])
    bad = U1[:, 1].copy()
    bad[0] = np.inf                       # the FMU refuses non-finite input
    with pytest.raises(FMICallError) as info:
        p.dynamics(H, x, bad)
    assert info.value.function == "fmi2SetReal"
    assert info.value.time == pytest.approx(H)
    assert p.closed and _folders(unzip) == []
    with pytest.raises(FMUError, match="was released after fmi2SetReal"):
        p.dynamics(0.0, p.initial_state(), U1[:, 0])
    p.close()                             # after an error: does nothing


def test_declined_step_keeps_the_instance(paper_fmu, unzip):
    """fmi2Discard from fmi2DoStep (FMI 2.0 lets a slave decline a step):
    FMICallError, the instance kept, only a restart from t_0 accepted.  The
    exported FMU never declines, so the block's bound fmi2DoStep is
    replaced by one that does, once."""
    from fmpy.fmi1 import FMICallException
    from fmpy.fmi2 import fmi2Discard

    with FMUSlave(paper_fmu, H, "p", start_values=_start(U1),
                  tempdir=unzip) as p:
        plain = _response(p, U1)
        real = p._do_step

        def decline(*args):
            raise FMICallException("fmi2DoStep", fmi2Discard)
        p._do_step = decline
        x = p.initial_state()
        with pytest.raises(FMICallError, match="instance is kept") as info:
            p.dynamics(0.0, x, U1[:, 0])
        assert (info.value.function, info.value.status) == ("fmi2DoStep",
                                                            "fmi2Discard")
        assert not p.closed and p.step_index is None and p.fmu_time is None
        p._do_step = real
        with pytest.raises(FMUError, match="declined its last step"):
            p.dynamics(H, x, U1[:, 1])
        assert np.array_equal(_response(p, U1), plain)   # reset from t_0
