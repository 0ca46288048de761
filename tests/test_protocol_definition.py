"""The symbolic protocol definition (masndo/protocols): what a definition
holds and what it refuses, checked against the equations of
docs/theory.md written out again here."""

import numpy as np
import pytest
import sympy as sp

from masndo.errors import ProtocolError
from masndo.models import get_model
from masndo.protocols import (
    Block, Corrected, DSCProtocol, Paper, Protocol, get_protocol,
    parameter_entries, register)
from masndo.models.base import StrictFeedbackModel
from masndo.protocols.base import PROTOCOLS

from helpers import ring_network


def _numbers(expr, values):
    return np.array(sp.Matrix(expr).xreplace(values), dtype=float).ravel()


@pytest.mark.parametrize("model", ["paper", "arm", "overactuated",
                                   "flexible_joint"])
def test_the_corrected_first_law_is_the_page_s(model):
    """alpha^1 of the definition, at random numbers for every symbol,
    against docs/theory.md's formula evaluated with numpy."""
    mdl = get_model(model)
    d = get_protocol("corrected").definition(mdl)
    a, m = d.symbols, mdl.m
    rng = np.random.default_rng(1)
    law = d.block("law1")
    values = {s: rng.uniform(0.5, 1.5) for s in
              set().union(*[sp.Matrix(e).free_symbols
                            for e in law.outputs.values()])}
    cm = mdl.compile({k: float(values[p]) for k, p in mdl.symbols[3].items()
                      if p in values})
    x1 = np.array([values.get(s, 0.0) for s in a.x(1)], dtype=float)
    get = lambda vec: np.array([values[s] for s in vec], dtype=float)  # noqa
    C = np.array([[values[a.gain("C1", (m, m))[r, c]] for c in range(m)]
                  for r in range(m)])
    b = values[a.deg] + values[a.h]
    rhs = (-cm.F(1, x1) - get(a.signal("Dhat1")) +
           (get(a.neighbours("v")) + values[a.h] * get(a.leader("dyr")) -
            C @ get(a.signal("z1"))) / b)
    want = np.linalg.solve(cm.G(1, x1), rhs)
    got = _numbers(law.outputs["alpha1"], values)
    np.testing.assert_allclose(got, want, rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(
        _numbers(law.outputs["c1"], values),
        b * cm.G(1, x1).T @ get(a.signal("z1")), rtol=1e-13)


def test_final_law_uses_the_right_inverse_of_a_wide_G():
    """Overactuated (s = 3 > m = 2): u = G^T (G G^T)^-1 r, numerically."""
    mdl = get_model("overactuated")
    d = get_protocol("paper").definition(mdl)
    a = d.symbols
    u = d.block("law2").outputs["u"]
    assert u.shape == (3, 1)
    rng = np.random.default_rng(2)
    values = {s: rng.normal() for s in u.free_symbols}
    G = np.array(a.G(2).xreplace(values), dtype=float)
    Cz = sp.Matrix(a.gain("C2", (2, 2))) * (a.x(2) - a.signal("abar1"))
    r = -Cz - a.signal("c1") - a.F(2) - a.signal("Dhat2") + a.signal("dabar1")
    r = _numbers(r, values)
    np.testing.assert_allclose(_numbers(u, values),
                               G.T @ np.linalg.solve(G @ G.T, r), rtol=1e-12)


def test_paper_first_law_and_blocks_of_both_protocols():
    mdl = get_model("paper")
    c = get_protocol("corrected").definition(mdl)
    p = get_protocol("paper").definition(mdl)
    assert [b.name for b in c.blocks] == [
        "consensus", "monitor", "ndo1", "ndo2", "message", "law1",
        "filter1", "law2"]
    assert [b.name for b in p.blocks] == [
        "consensus", "monitor", "ndo1", "ndo2", "law1", "filter1", "law2"]
    a = p.symbols
    w = a.signal("z1") + a.h * a.leader("yr")
    C = a.gain("C1", (2, 2))
    want = -(C * w + a.F(1) + a.signal("Dhat1"))          # G^1 = I
    assert sp.simplify(p.block("law1").outputs["alpha1"] - want) == \
        sp.zeros(2, 1)
    # the printed law reads the leader's y_r, not its derivative
    kinds = p.depends_on("alpha1")
    assert "leader" in kinds and "neighbours" in kinds
    # the corrected message reads only the agent's own states
    assert c.depends_on("v") <= {"plant", "state", "gain", "model"}


def test_order_puts_every_output_after_what_it_reads():
    d = get_protocol("corrected").definition(get_model("flexible_joint"))
    seen = {f"x{q}" for q in range(1, 5)} | {f"D{q}" for q in range(1, 5)}
    for block, sig in d.order:
        expr = d.block(block).outputs[sig]
        reads = {d.symbols.info[s].signal for s in sp.Matrix(expr).free_symbols
                 if d.symbols.info[s].kind == "own"}
        assert reads <= seen, (block, sig, reads - seen)
        seen.add(sig)
    assert {s for _, s in d.order} >= {"u", "alpha1", "alpha3", "z4", "v"}


def test_without_the_observer_the_estimates_are_zero_and_stateless():
    d = get_protocol("corrected").definition(get_model("arm"), use_ndo=False)
    for q in (1, 2, 3):
        b = d.block(f"ndo{q}")
        assert b.states == {} and b.inputs == []
        assert b.outputs[f"Dhat{q}"] == sp.zeros(2, 1)
    assert not any(name.startswith(("L", "p")) for name in d.gains())


def test_parameter_entries_are_gains_then_model_parameters():
    d = get_protocol("paper").definition(get_model("paper"))
    entries = parameter_entries(d)
    names = [e[0] for e in entries]
    assert names[-1] == "model" and entries[-1][1] == "c"
    gains = [n for n in names if n != "model"]
    assert gains == sorted(gains)
    assert gains.count("C1") == 4 and gains.count("tau1") == 2


class _Loop(DSCProtocol):
    name = "test-loop"
    messages = ("x1",)

    def first_level(self, a):
        # alpha1 reads the filter's dabar1, which reads alpha1: a loop
        z1, dabar = a.signal("z1"), a.signal("dabar1")
        return Block("law1", [z1, dabar], {"alpha1": -z1 + dabar, "c1": z1})


class _Bad(Protocol):
    name = "test-bad"
    messages = ("w",)

    def blocks(self, a, use_ndo=True):
        x1 = a.x(1)
        other = a.signal("q")
        return [
            Block("b1", [x1], {"w": x1 + a.neighbours("w")}),    # not input
            Block("b2", [x1, other], {"w": x1}),                 # twice
            Block("b3", [sp.Matrix([a.deg])], {"r": x1}),        # not signal
        ]


def test_a_definition_that_cannot_be_used_is_refused_with_every_problem():
    with pytest.raises(ProtocolError) as err:
        _Bad().definition(get_model("paper"))
    text = str(err.value)
    assert "test-bad" in text and "'paper'" in text
    assert "reads neighbours signal 'w', which is not among its inputs" in text
    assert "published by both 'b1' and 'b2'" in text
    assert "reads 'q', which no block publishes" in text
    assert "input graph_deg is not a signal" in text
    assert "block 'b3', r: reads plant signal 'x1'" in text


def test_an_algebraic_loop_among_blocks_is_refused():
    with pytest.raises(ProtocolError, match="algebraic loop among the "
                       "agent's blocks"):
        _Loop().definition(get_model("paper"))


def test_a_message_that_reads_the_neighbours_is_refused():
    class Echo(Corrected):
        name = "test-echo"

        def message(self, a):
            return Block("message", [a.x(1), a.neighbours("v")],
                         {"v": a.x(1) + a.neighbours("v")})

    with pytest.raises(ProtocolError, match=r"message\(s\) \['v'\] depend on "
                       "the neighbours"):
        Echo().definition(get_model("paper"))


def test_neighbours_only_of_declared_messages_and_leader_names():
    class Stray(Paper):
        name = "test-stray"

        def first_level(self, a):
            a.neighbours("v")

    with pytest.raises(ProtocolError, match=r"'v' is not one of the "
                       r"protocol's messages \['x1'\]"):
        Stray().definition(get_model("paper"))
    a = get_protocol("paper").definition(get_model("paper")).symbols
    with pytest.raises(ProtocolError, match="the leader publishes"):
        a.leader("dddyr")


def test_registry():
    assert {"corrected", "paper"} <= set(PROTOCOLS)
    assert get_protocol("corrected") is PROTOCOLS["corrected"]
    assert isinstance(get_protocol(Paper), Paper)
    with pytest.raises(ProtocolError, match="unknown protocol 'nope'"):
        get_protocol("nope")

    class Other(Paper):
        name = "paper"
    with pytest.raises(ProtocolError, match="already registered"):
        register(Other)
    assert type(PROTOCOLS["paper"]) is Paper


def test_a_law_that_switches_is_refused():
    class Switching(Corrected):
        name = "test-switching"

        def first_level(self, a):
            blk = super().first_level(a)
            z1 = a.signal("z1")
            blk.outputs["alpha1"] = blk.outputs["alpha1"] - sp.Matrix(
                [sp.Min(z1[0], 1), sp.Abs(z1[1])])
            return blk

    with pytest.raises(ProtocolError) as err:
        Switching().definition(get_model("paper"))
    assert "block 'law1', alpha1: uses ['Abs', 'Min'], which switch" in \
        str(err.value)


# -- review findings 3, 4, 10 and 12 ----------------------------------------

class _Collide(StrictFeedbackModel):
    """A 2-level model whose parameter ``p1`` is named as the observer's
    gain p^1."""

    name = "test-collide"
    n, m, s = 2, 2, 2
    description = "test"
    citation = ""
    parameters = {"p1": 0.7}

    def equations(self, x, p):
        x1, _ = x
        return ([sp.Matrix([p["p1"] * x1[0], x1[1]]), sp.zeros(2, 1)],
                [sp.eye(2), sp.eye(2)], None)


def test_a_model_parameter_named_as_a_gain_is_refused():
    with pytest.raises(ProtocolError) as err:
        Corrected().definition(_Collide())
    text = str(err.value)
    assert ("model 'test-collide' has a parameter 'p1', which is also the "
            "name of a gain of the protocol") in text
    assert "rename the model parameter" in text

    class WithC(Paper):                  # a user gain named as paper's c
        name = "test-gain-c"

        def first_level(self, a):
            blk = super().first_level(a)
            k = a.gain("c", (a.m,))
            blk.outputs["alpha1"] = blk.outputs["alpha1"] - k
            return blk

    with pytest.raises(ProtocolError, match="model 'paper' has a parameter "
                       "'c', which is also the name of a gain"):
        WithC().definition(get_model("paper"))


class _Sizes(Corrected):
    """Every size mistake of review finding 4 at once."""

    name = "test-sizes"

    def dsc_filter(self, a, q):
        blk = super().dsc_filter(a, q)
        syms, d = blk.states[f"abar{q}"]
        return Block(blk.name, blk.inputs, blk.outputs,
                     states={f"abar{q}": (syms, d[:1, :])},
                     initial={f"abar{q}": sp.zeros(a.m + 1, 1),
                              "nope": sp.zeros(a.m, 1)})

    def monitor(self, a):
        return Block("monitor", [a.x(1)], {"ee": a.x(1)})

    def level(self, a, q):
        blk = super().level(a, q)
        if q == a.n:
            blk.outputs["u"] = blk.outputs["u"][:a.s - 1, :]
        return blk

    def outputs(self, n, m, s):
        return super().outputs(n, m, s) + [("z1x", "z1", m + 1)]


def test_size_mistakes_are_refused_together():
    with pytest.raises(ProtocolError) as err:
        _Sizes().definition(get_model("paper"))
    text = str(err.value)
    assert ("block 'filter1': state 'abar1' has 2 symbols but its derivative "
            "has shape (1, 1)") in text
    assert ("block 'filter1': state 'abar1' has 2 symbols but its initial "
            "value has shape (3, 1)") in text
    assert "`initial` names 'nope', which is not one of its states" in text
    assert ("`outputs()` lists 'e' reading signal 'e', which no block "
            "publishes") in text
    assert ("block 'law2' publishes 'u' with 1 entries; the model 'paper' "
            "has s = 2 inputs") in text
    assert ("`outputs()` lists 'z1x' with 3 entries, but 'z1' is published "
            "by 'consensus' with 2") in text


def test_a_protocol_without_u_is_refused():
    class NoU(Corrected):
        name = "test-no-u"

        def level(self, a, q):
            blk = super().level(a, q)
            if q == a.n:
                blk.outputs["uu"] = blk.outputs.pop("u")
            return blk

    with pytest.raises(ProtocolError, match="no block publishes the plant "
                       r"input 'u' \(2 entries\)"):
        NoU().definition(get_model("paper"))


class _NoGainValue(Corrected):
    name = "test-no-gain-value"

    def first_level(self, a):
        blk = super().first_level(a)
        k = a.gain("k1", (a.m,))
        blk.outputs["alpha1"] = (blk.outputs["alpha1"]
                                 - sp.diag(*k) * a.signal("z1"))
        return blk


def test_a_gain_without_a_value_is_refused_naming_the_agent():
    from masndo.protocols.params import default_values
    net = ring_network("paper", N=3, protocol=_NoGainValue())
    with pytest.raises(ProtocolError) as err:
        default_values(net.protocol_spec, net.agents[1], agent_name="A2")
    text = str(err.value)
    assert ("protocol 'test-no-gain-value', agent A2 of model 'paper': the "
            "blocks read gain(s) ['k1'], which `gain_values(agent)` does not "
            "return") in text
    assert "return a value for each from `_NoGainValue.gain_values`" in text
    with pytest.raises(ProtocolError, match=r"agent A1 of model 'paper': "
                       r"the blocks read gain\(s\) \['k1'\]"):
        net.parameter_values(0)


def test_a_nonlinear_observer_needs_no_linear_gains():
    from masndo.blocks import NonlinearGain
    from masndo.protocols.params import default_values
    net = ring_network("paper", N=3)
    ag = net.agents[0]
    ag.ndo = [NonlinearGain(lambda x: x[-2:], lambda x: np.eye(2), 2),
              ag.ndo[1]]
    vals = default_values(net.protocol_spec, ag)
    assert "L1" not in vals and "p1" not in vals
    np.testing.assert_array_equal(vals["L2"], ag.ndo[1].L_matrix)
    assert vals["c"] == get_model("paper").parameters["c"]


class _Rules(Corrected):
    name = "test-rules"

    def first_level(self, a):
        blk = super().first_level(a)
        Cx = a.gain("Cx", (a.m, a.m))                  # no rule
        k = a.gain("k", (a.m,), rule="positive")
        K = a.gain("K", (a.m, a.m), rule="positive")
        z1 = a.signal("z1")
        blk.outputs["alpha1"] = (blk.outputs["alpha1"] - Cx * z1
                                 - sp.diag(*k) * z1 - K * z1)
        return blk


def test_gain_rules_are_declared_and_checked_as_declared():
    from masndo.errors import MasndoError
    from masndo.protocols.params import coerce_gain
    d = _Rules().definition(get_model("paper"))
    assert [d.gain_rule(g) for g in ("C1", "C2", "tau1", "L1", "p1",
                                     "Dhat01", "Cx", "k", "K")] == [
        "spd", "spd", "positive", None, None, None, None, "positive",
        "positive"]
    # a gain named C* without a rule takes a non-symmetric matrix
    np.testing.assert_array_equal(coerce_gain(d, "Cx", [[1, 2], [0, 1]], "w"),
                                  [[1, 2], [0, 1]])
    np.testing.assert_array_equal(coerce_gain(d, "L1", [[1, 2], [0, -1]],
                                              "w"), [[1, 2], [0, -1]])
    for name, bad, msg in (
            ("C1", [[1, 2], [0, 1]], "must be symmetric"),
            ("C2", [1.0, -1.0], "must be positive definite"),
            ("tau1", [0.1, 0.0], "must be > 0"),
            ("k", -1.0, "must be > 0"),
            ("K", [[1, 0], [0, 1]], r"must be > 0 \(every entry; the gain "
                                    r"'K' is declared 'positive'\)")):
        with pytest.raises(MasndoError, match=msg) as err:
            coerce_gain(d, name, bad, f"params[{name!r}]")
        assert isinstance(err.value, ValueError)
    np.testing.assert_array_equal(coerce_gain(d, "k", 2.0, "w"), [2.0, 2.0])
    a = d.symbols
    with pytest.raises(ProtocolError, match="rule 'spd' needs a square"):
        a.gain("v", (2,), rule="spd")
    with pytest.raises(ProtocolError, match="rule 'sym' is not one of"):
        a.gain("w", (2, 2), rule="sym")
    with pytest.raises(ProtocolError, match=r"gain 'K' declared with two "
                       r"rules \('positive' and 'spd'\)"):
        a.gain("K", (2, 2), rule="spd")


def test_check_params_suggests_and_explains():
    from masndo.errors import SettingsError
    from masndo.protocols.params import check_params, parameter_names
    d = get_protocol("corrected").definition(get_model("paper"))
    names = ["A1", "A2"]
    with pytest.raises(SettingsError) as err:
        check_params(names, [d, d], {"A1_C11": 1, "Cl": 2, "zz": 1})
    text = str(err.value)
    assert "'A1_C11' is not a parameter of this loop; did you mean 'A1_C1'" \
        in text
    assert "'Cl' is not a parameter of this loop; did you mean 'C2' or " \
        "'C1'?" in text
    assert "'zz' is not a parameter of this loop; see `loop.params`" in text
    # A1's level-1 observer is a NonlinearGain: the built loop lacks its
    # L1, p1
    available = set(parameter_names(names, [d, d])) - {"A1_L1", "A1_p1"}
    with pytest.raises(SettingsError) as err:
        check_params(names, [d, d], {"A1_L1": 1, "A2_L1": 1},
                     available=available)
    problems = err.value.problems
    assert problems == [
        "'A1_L1' is not a parameter of this loop (agent A1: its observer at "
        "level 1 is a NonlinearGain, whose P and L the blocks call instead "
        "of the linear gains 'L1'); drop it"]
    off = get_protocol("corrected").definition(get_model("paper"), False)
    with pytest.raises(SettingsError, match=r"'p2' is not a parameter of "
                       r"this loop \(agent A1: the loop runs without "
                       r"observers \(use_ndo=False\)"):
        check_params(["A1"], [off], {"p2": 0.1})
