"""Imperfect communication in the sampled loop (masndo.loop.communication):
ideal channels give today's samples bit for bit; delays shift the received
sequence exactly; lost messages are held where the seeded draws say; the
noise has the stated statistics; event-triggered sending saves messages
within a stated tracking bound; bad values are refused by name.

The received values are read back from the loop's own outputs: with the
consensus error ``z1_i = b_i x1_i - sum_j a_ij x1_j^recv - h_i y_r`` (Eq. 2,
``b_i = deg_i + h_i``), agent A2 (neighbour A1 only, unpinned) received
``x1_1^recv = x1_2 - z1_2`` and A1 (pinned, neighbour A2) received
``x1_2^recv = 2 x1_1 - y_r - z1_1``.
"""

import numpy as np
import pytest

import masndo
from masndo.blocks import Sinusoid, SumOfSinusoids
from masndo.errors import ScenarioError, SettingsError
from masndo.loop.communication import (
    CHUNK, Communication, loss_draws, message_edges, noise_sequence)

H = 2e-3                # the sample step
SHORT = 0.3             # horizon of the channel tests: 150 samples
LONG = 2.0              # horizon of the trigger tests: 1000 samples
READ_TOL = 1e-12        # a received value recovered from z1 (round-off)
C1 = 10.0               # first-level gain of both agents


@pytest.fixture(scope="module")
def network():
    """Leader -> A1 (pinned) <-> A2, the paper's model."""
    A = np.array([[0.0, 1.0], [1.0, 0.0]])
    leader = [SumOfSinusoids([Sinusoid(1.0, 0.5, 0.0)]),
              SumOfSinusoids([Sinusoid(1.0, 0.5, np.pi / 2)])]
    agents = [masndo.Agent("paper", x0=[0.2, 0.1, 0.0, 0.0], C=[C1, 10.0],
                           tau=0.02),
              masndo.Agent("paper", x0=[-0.1, 0.2, 0.0, 0.0], C=[C1, 10.0],
                           tau=0.02)]
    return masndo.Network(A, agents, leader, pinning=[1.0, 0.0])


def _run(network, comm, horizon=SHORT):
    with network.sampled_loop(H, communication=comm) as loop:
        return masndo.simulate(loop, horizon=horizon, dt=H,
                               t_after=horizon / 2)


@pytest.fixture(scope="module")
def today(network):
    """The sampled loop as it was: no communication argument."""
    return _run(network, None)


@pytest.fixture(scope="module")
def today_long(network):
    return _run(network, None, LONG)


def _received(res):
    """``{(receiver, sender): x1 received, shape (2, K+1)}`` from z1."""
    x1 = {a: res.agent_signal(a, "x1") for a in ("A1", "A2")}
    z1 = {a: res.agent_signal(a, "z1") for a in ("A1", "A2")}
    yr = np.vstack([res.signal(f"yr[{k}]") for k in range(2)])
    return {("A2", "A1"): x1["A2"] - z1["A2"],
            ("A1", "A2"): 2.0 * x1["A1"] - yr - z1["A1"]}


def _held(res, receiver, sender):
    """The channel's held x1 after each sample's update: the value the
    receiver used at samples 0 .. K-1."""
    labels = list(res.response.state_labels)
    rows = [labels.index(f"{receiver}_channel_{sender}_held_x1[{k}]")
            for k in range(2)]
    return res.response.states[rows, 1:]


# ----------------------------------------------------------- ideal

def test_ideal_and_zero_threshold_give_todays_samples(network, today):
    """Communication() adds nothing; trigger=0 sends whenever the message
    changed, which passes every value through unchanged: both equal the
    sampled loop without communication bit for bit."""
    assert Communication().ideal and not Communication(trigger=0.0).ideal
    K = len(today.time) - 1
    for comm in (Communication(), Communication(trigger=0.0)):
        res = _run(network, comm)
        assert res.labels == today.labels
        assert np.array_equal(res.response.outputs, today.response.outputs)
        own = [res.response.state_labels.index(lab)
               for lab in today.response.state_labels]
        assert np.array_equal(res.response.states[own],
                              today.response.states)
        assert res.messages["sent"] == res.messages["possible"] == 2 * K
    assert today.messages == {"sent": 2 * K, "possible": 2 * K,
                              "delivered": 2 * K,
                              "by_agent": {"A1": K, "A2": K}, "edges": 2,
                              "samples": K}


def test_saved_metrics_hold_the_counts(today, tmp_path):
    import json
    today.save(tmp_path / "run")
    with open(tmp_path / "run" / "metrics.json") as f:
        assert json.load(f)["messages"] == today.messages


def test_continuous_run_has_no_message_counts(network):
    res = masndo.simulate(network, horizon=0.05, dt=0.01)
    assert res.messages is None


# ----------------------------------------------------------- delay

def test_delay_shifts_the_received_sequence_exactly(network, today):
    """d = 2 samples into A1, 5 into A2: what the receiver used at sample k
    (its held value, and as its consensus error z1 shows) is the sender's
    x1 at ``max(k - d, 0)``."""
    delay = {("A1", "A2"): 2, ("A2", "A1"): 5}
    res = _run(network, Communication(delay=[[0, 2], [5, 0]]))
    K = len(res.time) - 1
    recv = _received(res)
    for (rcv, snd), d in delay.items():
        x1 = res.agent_signal(snd, "x1")
        k = np.arange(K + 1)
        expect = x1[:, np.maximum(k - d, 0)]
        assert np.max(np.abs(recv[rcv, snd] - expect)) <= READ_TOL
        assert np.array_equal(_held(res, rcv, snd), expect[:, :K])
    assert np.max(np.abs(res.agent_signal("A2", "y")
                         - today.agent_signal("A2", "y"))) > 1e-6
    m = res.messages
    assert m["sent"] == m["possible"] == 2 * K
    assert m["delivered"] == (K - 2) + (K - 5)


# ----------------------------------------------------------- loss

def _uniform(seed, i, j, K):
    """The documented draws, generated here: chunk c from
    ``default_rng(SeedSequence(seed, spawn_key=(0, i, j, c)))``."""
    out = [np.random.default_rng(np.random.SeedSequence(
        seed, spawn_key=(0, i, j, c))).random(CHUNK)
        for c in range(-(-K // CHUNK))]
    return np.concatenate(out)[:K]


def test_lost_messages_are_held(network):
    """Loss 0.3, with a delay of 1 sample into A1: the value used at k is
    the sender's of k - d when its draw says delivered, else the value of
    k - 1 (and the sender's of sample 0 before anything arrives)."""
    p, seed, delay = 0.3, 7, {("A1", "A2"): 1, ("A2", "A1"): 0}
    res = _run(network, Communication(delay=[[0, 1], [0, 0]], loss=p,
                                      seed=seed))
    K = len(res.time) - 1
    recv = _received(res)
    names = ["A1", "A2"]
    delivered = 0
    for (rcv, snd), d in delay.items():
        x1 = res.agent_signal(snd, "x1")
        lost = _uniform(seed, names.index(rcv), names.index(snd), K + 1) < p
        expect = np.empty_like(x1)
        expect[:, 0] = x1[:, 0]
        for k in range(1, K + 1):
            arrives = k >= d and not lost[k]
            expect[:, k] = x1[:, k - d] if arrives else expect[:, k - 1]
            delivered += arrives and k < K
        delivered += d == 0                         # sample 0, never lost
        assert 10 < lost[1:].sum() < K              # the test can fail
        assert np.max(np.abs(recv[rcv, snd] - expect)) <= READ_TOL
    assert res.messages["delivered"] == delivered
    assert res.messages["sent"] == res.messages["possible"]


def test_loss_rate_is_binomial():
    """Over 200000 draws per edge the lost fraction is within 4 binomial
    standard deviations of p, and the draws are those of the documented
    seeding (`_uniform`)."""
    n = 200_000
    for p in (0.05, 0.3):
        for i, j in ((0, 1), (1, 0)):
            u = loss_draws(3, i, j, n)
            assert np.array_equal(u[:5000], _uniform(3, i, j, 5000))
            rate = np.mean(u < p)
            assert abs(rate - p) <= 4 * np.sqrt(p * (1 - p) / n)
    assert not np.array_equal(loss_draws(3, 0, 1, 100),
                              loss_draws(3, 1, 0, 100))


# ----------------------------------------------------------- noise

def test_white_noise_statistics():
    n, std = 200_000, 0.02
    w = noise_sequence(5, 0, 1, n, 2, std)
    assert w.shape == (n, 2)
    for c in range(2):
        s = w[:, c].std()
        assert abs(s / std - 1) <= 4 * np.sqrt(0.5 / n)
        rho1 = np.corrcoef(w[:-1, c], w[1:, c])[0, 1]
        assert abs(rho1) <= 4 / np.sqrt(n)


def test_band_limited_noise_statistics():
    """The one-pole filter of corner f_c: std sigma, autocorrelation a^k
    (a = exp(-2 pi f_c h)) and the share of power above 10 f_c of its
    spectrum ``(1 - a^2) / (1 - 2 a cos w + a^2)``, whose integral from w
    to pi is ``pi - 2 arctan((1 + a) / (1 - a) tan(w / 2))``; bounds of 4
    standard errors (the variance of a sample variance of an AR(1)
    sequence is ``2 sigma^4 (1 + a^2) / ((1 - a^2) n)``)."""
    n, std, fc = 200_000, 0.02, 5.0
    a = np.exp(-2 * np.pi * fc * H)
    w = noise_sequence(5, 0, 1, n, 1, std, bandwidth=fc, h=H)[:, 0]
    rel = np.sqrt(2 * (1 + a * a) / ((1 - a * a) * n))
    assert abs(w.var() / std ** 2 - 1) <= 4 * rel
    se = np.sqrt((1 + a * a) / ((1 - a * a) * n))
    for lag in (1, 10, 50):
        rho = np.corrcoef(w[:-lag], w[lag:])[0, 1]
        assert abs(rho - a ** lag) <= 4 * se
    P = np.abs(np.fft.rfft(w)) ** 2
    omega = np.linspace(0, np.pi, len(P))
    w1 = 2 * np.pi * 10 * fc * H
    share = P[omega >= w1].sum() / P.sum()
    exact = 1 - 2 / np.pi * np.arctan((1 + a) / (1 - a) * np.tan(w1 / 2))
    assert abs(share / exact - 1) <= 0.1
    assert exact < 0.1                       # band-limited indeed


def test_noise_reaches_the_receiver(network):
    """What A2 used is A1's x1 plus the edge's noise sequence."""
    std, fc, seed = 0.01, 5.0, 3
    comm = Communication(noise=std, noise_bandwidth=fc, seed=seed)
    res = _run(network, comm)
    K = len(res.time) - 1
    with network.sampled_loop(H, communication=comm) as loop:
        _, messages = message_edges(loop.blocks, network.names)
    cols = [messages[0].index(f"x1[{k}]") for k in range(2)]
    n = noise_sequence(seed, 1, 0, K + 1, len(messages[0]), std, fc, H)
    err = _received(res)["A2", "A1"] - res.agent_signal("A1", "x1")
    assert np.max(np.abs(err - n[:, cols].T)) <= READ_TOL
    assert np.all(np.abs(err).max(axis=1) > std / 2)


# ----------------------------------------------------------- trigger

def test_event_trigger_saves_messages_within_the_bound(network, today_long):
    """With absolute threshold theta every received message is within
    theta of the sender's (the trigger rule), fewer are sent as theta
    grows, and the tracking error moves by at most
    ``||(L + H)^{-1} A||_inf (1 + 1 / C1) theta``: with z1 held near 0 by
    the first level, ``x1 = (L + H)^{-1} (H 1 y_r + A eps)`` for message
    errors ``|eps| <= theta`` (the quasi-static gain, 3 here), and the
    error on the neighbours' v feed-forward enters z1 through the gain
    C1, adding ``theta / C1`` of the same gain."""
    A = np.array([[0.0, 1.0], [1.0, 0.0]])
    LH = np.diag(A.sum(1) + [1.0, 0.0]) - A
    gain = np.abs(np.linalg.inv(LH) @ A).sum(1).max() * (1 + 1 / C1)
    e0 = np.vstack([today_long.agent_signal(a, "e") for a in ("A1", "A2")])
    sent = []
    for theta in (1e-3, 1e-2):
        res = _run(network, Communication(trigger=theta), LONG)
        recv = _received(res)
        for rcv, snd in recv:
            err = recv[rcv, snd] - res.agent_signal(snd, "x1")
            assert np.max(np.abs(err)) <= theta + READ_TOL
        e = np.vstack([res.agent_signal(a, "e") for a in ("A1", "A2")])
        diff = np.max(np.abs(e - e0))
        assert 0.1 * theta < diff <= gain * theta
        sent.append(res.messages["sent"])
        assert res.messages["possible"] == today_long.messages["possible"]
    assert sent[1] < sent[0] < today_long.messages["possible"]


def test_relative_threshold_saves_messages(network, today):
    res = _run(network, Communication(trigger=0.0, trigger_rel=0.05))
    assert res.messages["sent"] < today.messages["possible"]
    assert sum(res.messages["by_agent"].values()) == res.messages["sent"]


# ----------------------------------------------------------- refusals

@pytest.mark.parametrize("kw, where, rule", [
    (dict(delay=-1), "`delay`", "integer >= 0"),
    (dict(delay=1.5), "`delay`", "integer >= 0"),
    (dict(delay=[[0, -2], [1, 0]]), "`delay[0][1]`", "integer >= 0"),
    (dict(delay={("A1", "A2"): -1}), "`delay[('A1', 'A2')]`",
     "integer >= 0"),
    (dict(loss=1.0), "`loss`", "[0, 1)"),
    (dict(loss=-0.1), "`loss`", "[0, 1)"),
    (dict(noise=-1.0), "`noise`", ">= 0"),
    (dict(noise_bandwidth=0.0), "`noise_bandwidth`", "> 0"),
    (dict(trigger=-1e-3), "`trigger`", ">= 0"),
    (dict(trigger_rel=-0.1, trigger=0.0), "`trigger_rel`", ">= 0"),
    (dict(trigger_rel=0.1), "`trigger_rel`", "needs `trigger`"),
    (dict(seed=-1), "`seed`", ">= 0"),
])
def test_bad_values_are_refused(kw, where, rule):
    with pytest.raises(SettingsError) as exc:
        Communication(**kw)
    assert where in str(exc.value) and rule in str(exc.value)


def test_every_problem_at_once():
    with pytest.raises(SettingsError) as exc:
        Communication(delay=-1, loss=2.0, noise=-1.0, trigger=-1.0)
    assert len(exc.value.problems) == 4


def test_network_problems_are_refused(network):
    cases = [
        (Communication(delay=[[0, 1, 0], [1, 0, 0], [0, 0, 0]]), None,
         "`delay` must be one number or an N x N array (N = 2)"),
        (Communication(delay=[[3, 1], [1, 0]]), None,
         "`delay[0][0]` is a delay on a pair that is not an edge"),
        (Communication(delay={("A1", "A7"): 1}), None,
         "names agents that are not in the network"),
        (Communication(noise=0.1, noise_bandwidth=300.0), H,
         "`noise_bandwidth` must be at most the Nyquist frequency"),
    ]
    for comm, h, text in cases:
        with pytest.raises(SettingsError) as exc:
            comm.check(network, h=h)
        assert text in str(exc.value)
    with pytest.raises(SettingsError, match="Nyquist"):
        network.sampled_loop(H, communication=cases[3][0])
    with pytest.raises(SettingsError, match="masndo.Communication"):
        network.sampled_loop(H, communication={"delay": 1})


# ----------------------------------------------------------- scenario

def test_scenario_table(network):
    sc = masndo.load_scenario("paper")
    with pytest.raises(ScenarioError) as exc:
        sc.with_options(communication={"delay": 1})
    assert "`communication` needs a [sampling] table" in str(exc.value)
    with pytest.raises(ScenarioError) as exc:
        sc.with_options(step=0.01, communication={
            "delay": [[0, 1, 0, 0], [1, 0, 1, 0], [0, 1, 0, 1],
                      [1, 0, 1, 0]],
            "loss": 1.5, "lost": 0.1})
    msg = str(exc.value)
    for text in ("`communication.delay[3][0]` is a delay on a pair that is "
                 "not an edge", "`communication.loss` must be a "
                 "probability in [0, 1)", "`communication.lost` unknown "
                 "key"):
        assert text in msg
    comm = Communication(delay=2, loss=0.1, trigger=0.01)
    sampled = sc.with_options(step=0.01, communication=comm)
    assert sampled.communication == comm
    assert sampled.with_options(communication=False).communication is None
    assert sampled.with_options(step=False).communication is None
    with sampled.closed_loop() as loop:        # the scenario's loop has them
        assert loop.communication == comm
        assert len(loop.channels["channels"]) == 6


def test_sparse_topology_is_checked_by_edge():
    """A 1000-agent ring (N >= SPARSE_FROM: a sparse Topology): `check`
    and `delays` read the edges of the CSR adjacency; a delay off the ring
    is refused by name, as for a dense graph."""
    from types import SimpleNamespace
    from masndo.loop.graph import SPARSE_FROM, Topology
    N = SPARSE_FROM
    A = np.zeros((N, N))
    ring = np.arange(N)
    A[ring, (ring + 1) % N] = A[(ring + 1) % N, ring] = 1.0
    h = np.zeros(N)
    h[0] = 1.0
    import scipy.sparse as sps
    top = Topology.from_graph(sps.csr_array(A), pinning=h)
    assert top.sparse
    net = SimpleNamespace(topology=top)
    Communication(delay=3).check(net, h=H)
    D = Communication(delay=3).delays(top)
    assert np.array_equal(D, 3 * (A > 0))
    bad = np.zeros((N, N), dtype=int)
    bad[0, 1], bad[0, 2] = 2, 5                    # (0, 2) is no edge
    with pytest.raises(SettingsError) as err:
        Communication(delay=bad).check(net)
    assert "delay[0][2]" in str(err.value)
    assert "delay[0][1]" not in str(err.value)
    Communication(delay=bad * (A > 0)).check(net)     # on edges: fine
    with pytest.raises(SettingsError, match=r"A1 does not receive from A3"):
        Communication(delay={("A1", "A3"): 1}).check(net)
    assert np.array_equal(Communication(delay={("A1", "A2"): 4}).delays(
        top)[0, :3], [0, 4, 0])


# ----------------------------------------------------------- switching

SWITCH_ON = 0.101       # A1 stops receiving from A2 (sample 51 on)
SWITCH_PERIOD = 0.201   # ... and receives again from sample 101 on


@pytest.fixture(scope="module")
def switching(network):
    """A2 receives from A1 always; A1 from A2 on [0, 0.101) and again from
    0.201 (directed schedule of period 0.201); switch instants between
    samples, so the graph of sample k is unambiguous."""
    both = np.array([[0.0, 1.0], [1.0, 0.0]])
    one = np.array([[0.0, 0.0], [1.0, 0.0]])
    sched = masndo.Schedule.from_graphs(
        [0.0, SWITCH_ON], [both, one], pinning=[1.0, 0.0], directed=True,
        period=SWITCH_PERIOD)
    return masndo.Network(sched, list(network.agents), network.leader)


def _edge_on(K):
    """A1 <- A2 is in the active graph at sample k (hand-computed)."""
    t = np.arange(K + 1) * H
    return (t < SWITCH_ON) | (t >= SWITCH_PERIOD)


def test_inactive_edge_carries_nothing(switching):
    """Delay 2 on A1 <- A2: what A1 uses at k is A2's x1 of k - 2 only if
    the edge is there at k - 2 (sent) and at k (arrival); otherwise A1
    holds.  The always-present edge A2 <- A1 passes every sample.  The
    delivered count is the arrivals on present edges."""
    res = _run(switching, Communication(delay=[[0, 2], [0, 0]]))
    K = len(res.time) - 1
    on = _edge_on(K)
    assert on[:K].sum() < K - 40                    # the edge is off a while
    x1 = res.agent_signal("A2", "x1")
    expect = np.empty((2, K))
    expect[:, 0] = x1[:, 0]
    delivered = 0
    for k in range(1, K):
        arrives = k >= 2 and on[k] and on[k - 2]
        expect[:, k] = x1[:, k - 2] if arrives else expect[:, k - 1]
        delivered += arrives
    assert np.array_equal(_held(res, "A1", "A2"), expect)
    assert np.array_equal(_held(res, "A2", "A1"),
                          res.agent_signal("A1", "x1")[:, :K])
    m = res.messages
    assert m["delivered"] == delivered + K
    assert m["sent"] == m["possible"] == 2 * K


def test_ideal_switching_counts_present_edges(switching):
    """Ideal channels on a switching network: a message is delivered per
    sample on each edge of the active graph."""
    res = _run(switching, Communication())
    K = len(res.time) - 1
    m = res.messages
    assert m["delivered"] == K + int(_edge_on(K)[:K].sum())
    assert m["sent"] == m["possible"] == 2 * K
