"""python-control's internals that masndo relies on, on the installed
python-control (`masndo/control_adapter.py` lists them).

Each test checks one internal against an independent oracle (the public
API: ``dynamics``, ``output``, ``input_output_response`` of a system with a
known solution) and, when it fails, says which internal changed and that
``masndo/control_adapter.py`` is the module to update.
"""

import gc
import inspect
import re
import weakref

import numpy as np
import pytest
import control as ct

from masndo import control_adapter as adapter

ADAPTER = "masndo/control_adapter.py"


def _changed(internal, what):
    return (f"{ADAPTER} relies on python-control's {internal}, which has "
            f"changed in control {ct.__version__}: {what}.  Update the "
            f"adapter for this version, or install control{adapter.TESTED}"
            f" (the tested range)")


def _params(fn):
    return list(inspect.signature(fn).parameters)


def _block():
    """y = [x0 + 2 u0, t], x' = [-3 x0 + u0 u1] with a parameter k = -3."""
    return ct.nlsys(
        lambda t, x, u, p: np.array([p["k"] * x[0] + u[0] * u[1]]),
        lambda t, x, u, p: np.array([x[0] + 2 * u[0], t]),
        inputs=["a", "b"], outputs=["y", "s"], states=["x"],
        params={"k": -3.0}, name="blk")


def _loop():
    """Two blocks in series fed by w: P (x' = -x + u, y = x) and the
    static gain K (v = 2 y + w), u = v."""
    P = ct.nlsys(lambda t, x, u, p: -x + u, lambda t, x, u, p: x,
                 inputs=["u"], outputs=["y"], states=["x"], name="P")
    K = ct.nlsys(None, lambda t, x, u, p: 2 * u[0] + u[1],
                 inputs=["y", "w"], outputs=["v"], name="K")
    return ct.interconnect([P, K], connections=[["P.u", "K.v"],
                                                ["K.y", "P.y"]],
                           inplist=["K.w"], inputs=["w"],
                           outlist=["P.y", "K.v"], outputs=["y", "v"],
                           name="loop")


def test_tested_range_is_the_pin():
    """The adapter's `TESTED` is the range pinned in pyproject.toml, and
    the installed control lies in it."""
    from pathlib import Path
    pyproject = (Path(__file__).parents[1] / "pyproject.toml").read_text()
    assert f'"control{adapter.TESTED}"' in pyproject, (
        f"pyproject.toml must pin control{adapter.TESTED} as {ADAPTER}'s "
        f"TESTED says")
    low, high = re.match(r">=([\d.]+),<([\d.]+)$", adapter.TESTED).groups()
    version = tuple(int(v) for v in re.findall(r"\d+",
                                               ct.__version__)[:3])

    def as_tuple(text):
        return tuple(int(v) for v in text.split("."))
    assert as_tuple(low) <= version < as_tuple(high), _changed(
        "version", f"{ct.__version__} is outside {adapter.TESTED}")


def test_rhs_and_out_exist_with_their_signature():
    for name in ("_rhs", "_out"):
        fn = getattr(ct.NonlinearIOSystem, name, None)
        assert callable(fn), _changed(f"NonlinearIOSystem.{name}",
                                      "it no longer exists")
        assert _params(fn) == ["self", "t", "x", "u"], _changed(
            f"NonlinearIOSystem.{name}",
            f"its parameters are {_params(fn)}, not (self, t, x, u)")
    for cls in (ct.StateSpace, ct.InterconnectedSystem):
        assert issubclass(cls, ct.NonlinearIOSystem), _changed(
            f"{cls.__name__}", "it is no longer a NonlinearIOSystem")


def test_rhs_and_out_are_dynamics_and_output():
    """On real arguments they give what the public methods give, with the
    system's parameters."""
    blk = _block()
    x, u = np.array([0.7]), np.array([0.2, -1.5])
    for internal, mine, public in (
            ("NonlinearIOSystem._rhs", adapter.update, blk.dynamics),
            ("NonlinearIOSystem._out", adapter.output, blk.output)):
        got = np.asarray(mine(blk, 0.4, x, u))
        want = np.asarray(public(0.4, x, u))
        assert got.shape == want.shape and np.array_equal(got, want), \
            _changed(internal, f"it gives {got}, the public method {want}")
    assert adapter.update(blk, 0.0, x, u)[0] == -3.0 * 0.7 + 0.2 * -1.5


def test_rhs_and_out_pass_complex_arguments_through():
    """The complex-step Jacobians (masndo.blocks.jacobian) need the
    block's own code to see complex x and u."""
    blk = _block()
    x = np.array([0.7 + 1e-20j])
    u = np.array([0.2 + 0j, -1.5 + 1e-20j])
    dx = adapter.update(blk, 0.0, x, u)
    y = adapter.output(blk, 0.0, x, u)
    assert np.iscomplexobj(dx) and np.iscomplexobj(y), _changed(
        "NonlinearIOSystem._rhs/_out", "complex arguments are cast to float")
    assert np.imag(dx[0]) / 1e-20 == pytest.approx(-3.0 + 0.2)
    assert np.imag(y[0]) / 1e-20 == pytest.approx(1.0)


def test_compute_static_io():
    """``(ulist, ylist)``: the blocks' inputs, then their outputs followed
    by their inputs, solved by hand for the loop of `_loop`."""
    fn = getattr(ct.InterconnectedSystem, "_compute_static_io", None)
    assert callable(fn), _changed("InterconnectedSystem._compute_static_io",
                                  "it no longer exists")
    assert _params(fn) == ["self", "t", "x", "u"], _changed(
        "InterconnectedSystem._compute_static_io",
        f"its parameters are {_params(fn)}")
    sysm = _loop()
    x, w = np.array([0.5]), np.array([0.25])
    y = x[0]
    v = 2 * y + w[0]
    ulist, ylist = adapter.static_io(sysm, 0.0, x, w)
    # blocks P then K: inputs [u; y, w], outputs [y; v]
    np.testing.assert_allclose(ulist, [v, y, w[0]], err_msg=_changed(
        "InterconnectedSystem._compute_static_io", "ulist differs"))
    np.testing.assert_allclose(ylist, [y, v, v, y, w[0]], err_msg=_changed(
        "InterconnectedSystem._compute_static_io", "ylist differs"))


def test_interconnect_attributes():
    """The maps reproduce the interconnection of `_loop`."""
    sysm = _loop()
    missing = [a for a in adapter.INTERCONNECT_ATTRIBUTES
               if not hasattr(sysm, a)]
    assert not missing, _changed("InterconnectedSystem attributes",
                                 f"{missing} are gone")
    assert [s.name for s in sysm.syslist] == ["P", "K"]
    assert list(sysm.state_offset) == [0, 1]
    assert list(sysm.input_offset) == [0, 1]
    assert list(sysm.output_offset) == [0, 1]
    M = np.asarray(sysm.connect_map)
    np.testing.assert_array_equal(M, [[0, 1], [1, 0], [0, 0]],
                                  err_msg=_changed("connect_map",
                                                   "another layout"))
    np.testing.assert_array_equal(np.asarray(sysm.input_map),
                                  [[0], [0], [1]])
    np.testing.assert_array_equal(np.asarray(sysm.output_map),
                                  [[1, 0, 0, 0, 0], [0, 1, 0, 0, 0]])


def test_input_output_response_evaluates_the_instance_functions():
    """Through `evaluated_by`, input_output_response integrates the given
    update and output: x' = -2 x from 1 gives e^{-2t} (the loop's own
    would give e^{-t} with w = 0), and the outputs are the given ones; the
    system's own are back afterwards."""
    sysm = _loop()
    T = np.linspace(0.0, 1.0, 11)

    def update(t, x, u):
        return -2.0 * x

    def output(t, x, u):
        return np.array([x[0], 10.0])

    with adapter.evaluated_by(sysm, update, output):
        r = ct.input_output_response(sysm, T, 0.0, [1.0],
                                     solve_ivp_kwargs=dict(rtol=1e-10,
                                                           atol=1e-12))
    np.testing.assert_allclose(r.states[0], np.exp(-2 * T), rtol=1e-7,
                               err_msg=_changed(
                                   "input_output_response",
                                   "it no longer calls sys._rhs"))
    np.testing.assert_array_equal(r.outputs[1], 10.0, err_msg=_changed(
        "input_output_response", "it no longer calls sys._out"))
    assert "_rhs" not in vars(sysm) and "_out" not in vars(sysm)
    own = ct.input_output_response(sysm, T, 0.0, [1.0],
                                   solve_ivp_kwargs=dict(rtol=1e-10,
                                                         atol=1e-12))
    np.testing.assert_allclose(own.states[0], np.exp(T), rtol=1e-7)


def test_evaluated_by_restores_on_error_and_nests():
    sysm = _loop()
    own_rhs, _ = adapter.class_functions(sysm)
    with pytest.raises(ZeroDivisionError):
        with adapter.evaluated_by(sysm, None, None):
            1 / 0
    assert "_rhs" not in vars(sysm)
    x, w = np.array([0.5]), np.array([0.25])
    want = own_rhs(0.0, x, w)
    np.testing.assert_array_equal(sysm._rhs(0.0, x, w), want)
    with adapter.evaluated_by(sysm, "outer", "outer"):
        with adapter.evaluated_by(sysm, "inner", "inner"):
            assert sysm._rhs == "inner"
        assert sysm._rhs == "outer"
    assert "_rhs" not in vars(sysm)


def test_a_block_that_evaluates_itself_is_called_by_python_control():
    """`evaluates_itself` puts a subclass's own methods where python-control
    looks for a block's right-hand side and output: the response of
    x' = -2 x + u, y = 3 x with u = 1 from x(0) = 0 is the analytic
    y = 1.5 (1 - exp(-2 t)), and every evaluation went through them."""
    calls = {"update": 0, "output": 0}

    @adapter.evaluates_itself("own_update", "own_output")
    class Lag(ct.NonlinearIOSystem):
        def own_update(self, t, x, u):
            calls["update"] += 1
            return -2.0 * x + u

        def own_output(self, t, x, u):
            calls["output"] += 1
            return 3.0 * x

    never = lambda t, x, u, params: pytest.fail("updfcn/outfcn called")
    sys = Lag(never, never, inputs=["u"], outputs=["y"], states=["x"],
              name="lag")
    t = np.linspace(0.0, 2.0, 21)
    resp = ct.input_output_response(
        sys, t, np.ones_like(t), [0.0],
        solve_ivp_kwargs=dict(rtol=1e-10, atol=1e-12))
    if calls["update"] == 0 or calls["output"] == 0:
        pytest.fail(_changed("NonlinearIOSystem._rhs/_out as the methods "
                             "input_output_response calls",
                             "a subclass's own methods were not called"))
    np.testing.assert_allclose(resp.outputs, 1.5 * (1 - np.exp(-2 * t)),
                               rtol=0, atol=1e-8)


def test_copy_name_is_python_controls_copy_name():
    """`copy_name` names a copy as `InputOutputSystem.copy` does (with and
    without the prefix and suffix), or keeps the name given."""
    blk = _block()
    for use in (True, False):
        want = blk.copy(use_prefix_suffix=use).name
        got = adapter.copy_name(blk, None, use)
        if use and got != want:
            pytest.fail(_changed("InputOutputSystem._name_or_default",
                                 f"a copy is named {want!r}, the adapter "
                                 f"names it {got!r}"))
        if not use:                 # a new generic name each time
            assert re.fullmatch(r"sys\[\d+\]", got) and \
                re.fullmatch(r"sys\[\d+\]", want), (got, want)
    assert adapter.copy_name(blk, "mine") == "mine"


def test_facts_are_kept_off_the_block_and_released_with_it():
    blk = _block()
    adapter.facts(blk)["jacobian_method"] = "complex-step"
    assert adapter.fact(blk, "jacobian_method") == "complex-step"
    assert "jacobian_method" not in vars(blk)
    assert adapter.fact(blk, "nothing", default=3) == 3

    class Wrapper:
        continuous = blk
    w = Wrapper()
    assert adapter.fact(w, "jacobian_method") is None
    assert adapter.fact(w, "jacobian_method", inherited=True) == \
        "complex-step"
    ref = weakref.ref(blk)
    assert ref in {weakref.ref(k) for k in adapter._FACTS.keys()}
    del blk, w, Wrapper
    gc.collect()
    assert ref() is None                    # the table does not keep it
    assert ref not in {weakref.ref(k) for k in adapter._FACTS.keys()}


def test_only_the_adapter_touches_the_internals():
    """No other module of masndo, blocks or fmu calls ``._rhs``, ``._out``
    or ``_compute_static_io`` of a python-control system, nor defines
    them (a block that evaluates itself says so through
    `evaluates_itself`)."""
    from pathlib import Path
    root = Path(__file__).parents[1]
    pattern = re.compile(r"\._rhs\b|\._out\b|_compute_static_io|"
                         r"def _rhs\b|def _out\b|_name_or_default")
    found = []
    for folder in ("masndo", "blocks", "fmu"):
        for path in sorted((root / folder).rglob("*.py")):
            rel = path.relative_to(root).as_posix()
            if rel == "masndo/control_adapter.py":
                continue
            for k, line in enumerate(path.read_text().splitlines(), 1):
                if pattern.search(line):
                    found.append(f"{rel}:{k}: {line.strip()}")
    assert not found, ("python-control internals used outside " + ADAPTER +
                       ":\n" + "\n".join(found))
