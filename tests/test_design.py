"""The design check (`masndo.analysis.design.check_design`) against independent
computations: lambda_max(Delta) from an explicit inverse, lambda_max(L + I)
analytically, and each condition of Eq. 11 / Theorem 1 with a design chosen
to satisfy or to violate it."""

import copy
import json

import numpy as np
import pytest

import masndo
from masndo.blocks import LinearGain, NonlinearGain, Sinusoid, SumOfSinusoids
from masndo.analysis.design import PAPER_LAMBDA_MAX_DELTA, DesignReport, check_design

# The paper's graph (Section 1) and pinning (Section 3), written out here so
# that the oracle does not share code with masndo.loop.graph.
A_PAPER = np.array([[0, 1, 0, 0],
                    [1, 0, 1, 0],
                    [0, 1, 0, 1],
                    [0, 0, 1, 0]], dtype=float)
H_PAPER = np.diag([0.0, 1.0, 0.0, 0.0])


@pytest.fixture(scope="module")
def paper():
    return masndo.load_scenario("paper")


@pytest.fixture(scope="module")
def report(paper):
    return check_design(paper.network)


def _variant(paper, edit):
    """The paper scenario with its source dict edited by ``edit(data)``."""
    data = copy.deepcopy(paper.source)
    edit(data)
    return masndo.parse_scenario(data, origin="variant").network


def _conds(rep, prefix):
    return [c for c in rep.conditions if c["name"].startswith(prefix)]


def _set_all_ndo(data, L):
    for ag in data["agents"]:
        ag["ndo"] = [{"L": L, "p": g.get("p", 0.0)} for g in ag["ndo"]]


# -- lambda_max(Delta) --------------------------------------------------------

def test_lambda_max_delta_against_explicit_inverse(report):
    Ltilde = np.diag(A_PAPER.sum(axis=1)) - A_PAPER + H_PAPER
    Delta = np.linalg.inv(Ltilde)                      # Delta = Ltilde^-1
    oracle = np.max(np.linalg.eigvals(Delta).real)     # general eig, not eigh
    assert report.lambda_max_delta == pytest.approx(oracle, rel=1e-12)
    assert round(report.lambda_max_delta, 3) == 5.783


def test_lambda_max_L_plus_I_is_the_papers_number(report):
    # Path graph on 4 nodes: the eigenvalues of L are 2 - 2 cos(k pi / 4),
    # k = 0..3, so lambda_max(L) = 2 + sqrt(2) and lambda_max(L + I) =
    # 3 + sqrt(2) = 4.41421...  (2 + sqrt(2) = 3.414 is lambda_max(L).)
    k = np.arange(4)
    np.testing.assert_allclose(
        np.sort(np.linalg.eigvalsh(np.diag(A_PAPER.sum(1)) - A_PAPER)),
        np.sort(2 - 2 * np.cos(k * np.pi / 4)), atol=1e-12)
    assert report.lambda_max_L_plus_I == pytest.approx(3 + np.sqrt(2),
                                                       abs=1e-12)
    assert round(report.lambda_max_L_plus_I, 3) == PAPER_LAMBDA_MAX_DELTA
    assert "L + I" in report.explanation
    assert "4.414" in report.explanation and "5.783" in report.explanation


def test_eigenvalues_of_Ltilde_are_reported(report):
    Ltilde = np.diag(A_PAPER.sum(axis=1)) - A_PAPER + H_PAPER
    np.testing.assert_allclose(report.eigenvalues_Ltilde,
                               np.sort(np.linalg.eigvals(Ltilde).real),
                               rtol=1e-12)


# -- the paper's design -------------------------------------------------------

def test_table1_ndo_gains_fail_lambda_min_L_above_one(report):
    ndo = _conds(report, "Thm1: lmin(L^q)")
    assert len(ndo) == 4 * 2                       # 4 agents x n = 2 levels
    values = {(c["agent"], c["level"]): c["value"] for c in ndo}
    assert values[("A1", 1)] == pytest.approx(0.8)
    assert values[("A1", 2)] == pytest.approx(0.8)
    for a in ("A2", "A3", "A4"):
        assert values[(a, 1)] == pytest.approx(1.0)
        assert values[(a, 2)] == pytest.approx(1.0)
    assert not any(c["holds"] for c in ndo)
    assert all(c["threshold"] == 1.0 for c in ndo)
    assert all("0.8 I" in c["note"] for c in ndo)
    # kappa = min(..., lambda_min(L) - 1) = 0.8 - 1
    assert report.kappa == pytest.approx(-0.2)
    assert not report.holds


def test_eq11_gain_condition_of_the_paper_holds(report):
    eq11 = _conds(report, "Eq.11")
    assert [c["agent"] for c in eq11] == ["A1", "A2", "A3", "A4"]
    # G^1 = I: lambda_bar^1 = 1; k = 2: threshold = lambda_max(Delta) + 1
    Ltilde = np.diag(A_PAPER.sum(axis=1)) - A_PAPER + H_PAPER
    thr = 2 / 2 * (1 / np.linalg.eigvalsh(Ltilde).min()) + (1 + 1) / 2
    for c in eq11:
        assert c["value"] == pytest.approx(100.0)
        assert c["threshold"] == pytest.approx(thr, rel=1e-12)
        assert c["holds"]


def test_other_theorem_conditions_of_the_paper(report):
    filt = _conds(report, "Thm1: lmin(Gamma^-1)")
    assert len(filt) == 4 and all(c["value"] == pytest.approx(50.0) and
                                  c["holds"] for c in filt)
    cn = _conds(report, "Thm1: lmin(C^n)")
    assert len(cn) == 4 and all(c["value"] == pytest.approx(10.0) and
                                c["threshold"] == 0.5 and c["holds"]
                                for c in cn)
    # n = 2: there is no intermediate level 2 <= q <= n-1
    assert _conds(report, "Thm1: lmin(C^q)") == []
    k = _conds(report, "Thm1: k > 0")
    assert len(k) == 4 and all(c["value"] == 2.0 and c["holds"] for c in k)
    kap = _conds(report, "Thm1: kappa")
    assert len(kap) == 1 and not kap[0]["holds"]
    assert all(lb["method"].startswith("exact") and lb["value"] == 1.0
               for lb in report.lambda_bar)


# -- designs that hold, and each condition violated ---------------------------

def test_design_satisfying_every_condition_holds(paper):
    net = _variant(paper, lambda d: _set_all_ndo(d, 2.0))
    rep = check_design(net)
    assert rep.holds, rep.to_text()
    assert rep.failed() == []
    # kappa = min{k = 2, C^2 - 1/2 = 9.5, 1/tau - 1 = 49, L - 1 = 1}
    assert rep.kappa == pytest.approx(1.0)


def _tau(d, v):
    d["defaults"]["tau"] = v


def _c2(d, v):
    d["defaults"]["C"] = [100.0, v]


def _c1(d, v):
    d["defaults"]["C"] = [v, 10.0]


@pytest.mark.parametrize("edit, prefix, value, threshold", [
    (lambda d: _tau(d, 2.0), "Thm1: lmin(Gamma^-1)", 0.5, 1.0),
    (lambda d: _c2(d, 0.4), "Thm1: lmin(C^n)", 0.4, 0.5),
    (lambda d: _c1(d, 6.5), "Eq.11", 6.5, 1 / 0.17290908 + 1),
])
def test_each_violated_condition_is_reported(paper, edit, prefix, value,
                                             threshold):
    def both(d):
        _set_all_ndo(d, 2.0)
        edit(d)
    rep = check_design(_variant(paper, both))
    failed = rep.failed()
    names = {c["name"] for c in failed}
    assert any(n.startswith(prefix) for n in names), rep.to_text()
    for c in _conds(rep, prefix):
        assert c["value"] == pytest.approx(value)
        assert c["threshold"] == pytest.approx(threshold, rel=1e-6)
        assert not c["holds"]
    assert not rep.holds


def test_k_nonpositive_fails(paper):
    net = _variant(paper, lambda d: _set_all_ndo(d, 2.0))
    rep = check_design(net, k=[2.0, 2.0, 0.0, 2.0])
    bad = [c for c in rep.failed() if c["name"] == "Thm1: k > 0"]
    assert [c["agent"] for c in bad] == ["A3"]
    assert rep.kappa == 0.0 and not rep.holds


def test_bad_k_is_refused_with_the_fix(paper):
    with pytest.raises(ValueError, match="`k`.*one value per agent"):
        check_design(paper.network, k=[1.0, 2.0])


def test_without_ndo_the_observer_conditions_fail(paper):
    net = paper.with_options(use_ndo=False).network
    rep = check_design(net)
    ndo = _conds(rep, "Thm1: lmin(L^q)")
    assert all(c["value"] == 0.0 and not c["holds"] and "use_ndo" in
               c["note"] for c in ndo)


# -- state-dependent G, NonlinearGain -----------------------------------------

def _arm_network(ndo2=None):
    m = 2
    gains = [LinearGain(2 * np.eye(m)),
             ndo2 or LinearGain(3 * np.eye(m)),
             LinearGain(2 * np.eye(m))]
    agents = [masndo.Agent("arm", x0=np.full(6, 0.1 * i), C=[20, 10, 10],
                           ndo=gains) for i in range(3)]
    leader = [SumOfSinusoids([Sinusoid(1.0, 0.5)]),
              SumOfSinusoids([Sinusoid.cos(1.0, 0.5)])]
    ring = np.ones((3, 3)) - np.eye(3)
    return masndo.Network(ring, agents, leader, pinning=[1, 0, 0])


def _arm_lambda_bar2(x):
    """lambda_max(G^2 G^2^T) of the arm with default parameters, written
    out from M(q) (uniform links, m = l = 1, Kt = 1): independent oracle."""
    q2 = x[1]
    lc, I = 0.5, 1.0 / 12
    M11 = lc ** 2 + (1 + lc ** 2 + 2 * lc * np.cos(q2)) + 2 * I
    M12 = lc ** 2 + lc * np.cos(q2) + I
    M22 = lc ** 2 + I
    G = np.linalg.inv(np.array([[M11, M12], [M12, M22]]))
    return np.linalg.eigvalsh(G @ G.T).max()


class _Run:
    """A stand-in for a SimulationResult: given states of each agent."""

    def __init__(self, states):
        self.states = states          # {agent: array (n*m, K)}

    def agent_signal(self, agent, base):
        q = int(base[1:])
        return self.states[agent][2 * (q - 1):2 * q]


def test_state_dependent_G_over_a_run():
    net = _arm_network()
    K = 50
    t = np.linspace(0, 1, K)
    states = {a: np.vstack([np.sin(t + k) * (1 + i) for k in range(6)])
              for i, a in enumerate(net.names)}
    rep = check_design(net, result=_Run(states))
    lb = {(d["agent"], d["level"]): d for d in rep.lambda_bar}
    for a in net.names:
        assert lb[(a, 1)]["method"].startswith("exact")
        assert "run" in lb[(a, 2)]["method"]
        oracle = max(_arm_lambda_bar2(states[a][:, k]) for k in range(K))
        assert lb[(a, 2)]["value"] == pytest.approx(oracle, rel=1e-10)
    # n = 3: the intermediate level q = 2 has its condition
    c2 = _conds(rep, "Thm1: lmin(C^q)")
    assert [c["level"] for c in c2] == [2, 2, 2]
    for c in c2:
        assert c["threshold"] == pytest.approx(
            (lb[(c["agent"], 2)]["value"] + 1) / 2)
        assert c["holds"] == (10 > c["threshold"])


def test_state_dependent_G_over_a_box_is_labelled_an_estimate():
    net = _arm_network()
    rep = check_design(net, box=0.5, samples=200)
    for d in rep.lambda_bar:
        if d["level"] == 2:
            assert "sampled" in d["method"] and "estimate" in d["method"]
            assert d["value"] >= _arm_lambda_bar2(
                net.agents[net.names.index(d["agent"])].x0) - 1e-12


def test_nonlinear_gain_is_evaluated_at_x0():
    P = lambda xb: 3 * xb[-2:] + xb[-2:] ** 3               # noqa: E731
    L = lambda xb: np.diag(3 + 3 * xb[-2:] ** 2)            # noqa: E731
    net = _arm_network(NonlinearGain(P, L, 2))
    rep = check_design(net)
    for c in _conds(rep, "Thm1: lmin(L^q)"):
        if c["level"] == 2:
            x0 = net.agents[net.names.index(c["agent"])].x0
            assert c["value"] == pytest.approx(3 + 3 * x0[3] ** 2)
            assert "x0" in c["note"]


# -- the report object --------------------------------------------------------

def test_to_dict_is_json_and_complete(report):
    d = json.loads(json.dumps(report.to_dict()))
    assert d["holds"] is False
    assert d["lambda_max_delta"] == pytest.approx(5.7834, abs=1e-4)
    assert d["lambda_max_L_plus_I"] == pytest.approx(4.4142, abs=1e-4)
    assert len(d["conditions"]) == len(report.conditions)
    for c in d["conditions"]:
        assert set(c) >= {"name", "agent", "level", "value", "threshold",
                          "holds"}


def test_to_text_is_a_table_with_every_condition(report):
    text = report.to_text()
    assert isinstance(report, DesignReport)
    header = [ln for ln in text.splitlines() if ln.startswith("condition")]
    assert len(header) == 1
    for word in ("agent", "value", "threshold", "holds"):
        assert word in header[0]
    rows = [ln for ln in text.splitlines()
            if ln.startswith(("Eq.11", "Thm1"))]
    assert len(rows) == len(report.conditions)
    assert sum(ln.rstrip().endswith("NO") for ln in rows) == \
        len(report.failed())
    assert "5.7834" in text and "4.4142" in text


def test_what_theorem_1_does_not_cover_is_said(paper):
    """A protocol other than the paper's DSC laws and saturated inputs are
    named in the report; the paper's own network has no such note."""
    import dataclasses
    paper = paper.network
    assert check_design(paper).applies == ""
    lo = masndo.Network(paper.topology, paper.agents, paper.leader,
                        protocol="leader_observer")
    rep = check_design(lo)
    text = rep.to_text()
    assert "'leader_observer' is not the paper's" in text
    # its z1 has no neighbour coupling: Eq. 11 is neither held nor failed
    eq11 = [c for c in rep.conditions if c["name"].startswith("Eq.11")]
    assert len(eq11) == paper.topology.N
    assert all(c["holds"] is None and c["note"].startswith(
        "not applicable") for c in eq11)
    assert eq11[0] not in rep.failed()
    assert rep.holds == all(c["holds"] for c in rep.conditions
                            if not c["name"].startswith("Eq.11"))
    rows = [r for r in text.splitlines() if r.startswith("Eq.11")]
    assert len(rows) == paper.topology.N
    assert all(r.split()[-1] == "n/a" for r in rows)
    # the paper's network: a verdict on every Eq. 11 row
    assert all(isinstance(c["holds"], bool) for c in
               check_design(paper).conditions
               if c["name"].startswith("Eq.11"))
    sat = paper.with_agents([dataclasses.replace(a, u_max=2.0)
                             if nm == "A3" else a
                             for nm, a in zip(paper.names, paper.agents)])
    applies = check_design(sat).applies
    assert "Agents ['A3'] saturate their inputs" in applies
    assert "leader_observer" not in applies
