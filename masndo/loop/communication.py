"""Imperfect communication between the agents of a sampled loop.

`Communication` describes what happens to the messages the agents exchange
at the samples ``t_k = k h`` of a sampled loop (`masndo.loop.sampled`):

- **delay**: what agent i uses at sample k is what its neighbour j sent at
  sample ``k - d_ij`` (``d_ij`` samples, the same on every edge or one per
  edge); before the first message arrives (``k < d_ij``) i uses j's
  message of sample 0;
- **loss**: each message on each edge is lost with probability ``loss``
  (independent, seeded draws per edge and sample); the receiver then holds
  the last value it received.  The message of sample 0 is the receivers'
  starting value: it is never lost;
- **noise**: measurement noise of standard deviation ``noise``, added by
  the receiver to the value it holds, at every sample, independently per
  edge and message component; white at the sample rate, or band-limited
  (``noise_bandwidth``, the first-order filter of `noise_sequence`);
- **event-triggered sending**: agent j sends at sample k only if ``k == 0``
  or ``||m_k - m_last||_inf > trigger + trigger_rel ||m_k||_inf``, where
  ``m_k`` stacks every signal its neighbours read from it and ``m_last``
  is what it sent last; otherwise nothing is sent and every receiver holds
  its value.

The leader's signals (``yr``, ``dyr``, ``ddyr``) stay ideal.

On a switching network the channels sit on the union's edges, and an edge
absent from the graph active at sample k (``Schedule.index_at(t_k)``,
weight 0) carries nothing at k: nothing is delivered or counted (the
receiver holds), and what the sender sends at k does not enter the
edge's delay queue; what entered while the edge was there stays queued
and arrives at its sample if the edge is there then (`edge_on`).

How it is built.  `attach_channels` adds discrete python-control blocks of
step h to the sampled loop's blocks, so the loop stays one
`control.interconnect` (and `masndo.loop.onepass.OnePass` evaluates it):

- a *sender* block ``<j>_sender`` per agent that has receivers: inputs
  j's message signals (``x1[0]``, ``v[0]``, ...), outputs ``tx_x1[0]``, ...
  (what it sends: the message, or the last one sent when the trigger does
  not fire) and ``tx_sent[0]`` (1 when it sends at this sample); with a
  trigger, states ``m_last`` and the count of messages sent;
- a *channel* block ``<i>_channel_<j>`` per edge (i receives from j):
  inputs ``<j>__tx_x1[0]``, ..., ``<j>__tx_sent[0]``, outputs
  ``<j>__x1[0]``, ... (what i reads; `ClosedLoop` serves i's neighbour
  inputs from them), states the ``d_ij`` messages in transit (each with
  its sent flag), the value i holds and the count of messages delivered.

Both are functions of the sample index ``k = round(t / h)`` and their
state (the random draws are functions of ``(seed, edge, k)``), so
python-control may evaluate them any number of times at a sample.  With
`Communication` ``ideal`` no block is added (the loop is today's); with
``trigger=0`` and nothing else the blocks pass every message through
unchanged, so the samples are the same bit for bit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt
import control as ct

from masndo.blocks.signals import LEADER_SIGNALS, block_name
from masndo.errors import SettingsError
from masndo.loop.graph import nonzeros
from masndo.problems import Found, Problems, is_number

if TYPE_CHECKING:                                   # pragma: no cover
    from masndo.loop.graph import Topology
    from masndo.loop.network import Network

__all__ = ["Communication", "checked_communication", "attach_channels",
           "communication_problems",
           "message_edges", "message_counts", "noise_sequence",
           "loss_draws"]

#: Samples per chunk of seeded draws (the draws of a chunk are generated
#: together, from a seed of their own).
CHUNK = 1024

#: The prefix of a sender's outputs (``tx_x1[0]``) and its sent flag.
TX = "tx_"
SENT = "tx_sent"

_LOSS_STREAM, _NOISE_STREAM = 0, 1


@dataclass(frozen=True)
class Communication:
    """What happens to the agents' messages in a sampled loop.

    Parameters
    ----------
    delay : int, (N, N) array of int, or dict
        Samples of delay per edge, >= 0: one number for every edge, an
        (N, N) array (entry ij: the delay of what agent i receives from
        agent j; 0 off the edges; held as a tuple of row tuples) or
        ``{(receiver, sender): d}`` (agent names; unlisted edges 0).
    loss : float
        Probability in [0, 1) that one message on one edge is lost (the
        receiver holds the last value it received).
    noise : float
        Standard deviation (>= 0) of the additive measurement noise on
        received messages.
    noise_bandwidth : float or None
        Corner frequency (Hz, > 0, at most the Nyquist frequency
        ``1 / (2 h)``) of band-limited noise (`noise_sequence`); None:
        white noise at the sample rate.
    trigger : float or None
        Event-triggered sending: the absolute threshold (>= 0); None:
        every sample is sent.
    trigger_rel : float
        The relative threshold (>= 0), with `trigger`.
    seed : int
        The seed (>= 0) of the loss and noise draws.

    Raises
    ------
    SettingsError
        At construction, listing every problem of the values, each naming
        the field and the rule; from `check`, what needs the network.

    Notes
    -----
    The module docstring gives the rules (`masndo.loop.communication`).
    Every problem of the values is refused at construction; `check`
    refuses, in addition, what needs the network: an array of the wrong
    shape, delays on pairs that are not edges, unknown agent names.  A
    loop uses it through ``Network.sampled_loop(h, communication=...)``
    or a scenario's ``[communication]`` table.

    Examples
    --------
    >>> c = masndo.Communication(delay=1, loss=0.1, seed=3)
    >>> c.ideal, masndo.Communication().ideal
    (False, True)
    >>> top = masndo.Topology.from_graph([[0, 1], [1, 0]], pinning=[1, 0])
    >>> c.delays(top)
    array([[0, 1],
           [1, 0]])
    >>> masndo.Communication(loss=1.5)
    Traceback (most recent call last):
    ...
    masndo.errors.SettingsError: Communication: invalid communication ...
      - `loss` must be a probability in [0, 1) ...; found 1.5

    The paper's scenario, sampled at 10 ms with these messages:

    >>> sc = masndo.load_scenario("paper")
    >>> run = sc.with_options(step=0.01, communication=c).run(
    ...     horizon=0.1, dt=0.05, t_after=0.0)
    >>> run.messages["sent"], run.messages["possible"]
    (40, 40)
    """

    delay: npt.ArrayLike | dict[tuple[str, str], int] = 0
    loss: float = 0.0
    noise: float = 0.0
    noise_bandwidth: float | None = None
    trigger: float | None = None
    trigger_rel: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        delay = self.delay
        if isinstance(delay, (list, tuple, np.ndarray)):
            arr = np.asarray(delay, dtype=object)
            if arr.ndim == 2:           # hashable and comparable
                object.__setattr__(self, "delay", tuple(
                    tuple(row) for row in arr.tolist()))
        p = Problems("Communication", SettingsError, "communication")
        _value_problems(p, self, "")
        p.raise_if_any()

    @property
    def ideal(self) -> bool:
        """True for zero delay, no loss, no noise and no trigger."""
        d = self.delay
        zero_delay = (np.all(np.asarray(d, dtype=float) == 0)
                      if not isinstance(d, dict) else
                      all(v == 0 for v in d.values()))
        return bool(zero_delay and self.loss == 0 and self.noise == 0
                    and self.trigger is None)

    def check(self, network: Network, h: float | None = None,
              where: str = "") -> None:
        """Refuse (`SettingsError`, every problem at once, each naming the
        item and the rule) what `network` cannot use: an (N, N) delay of
        another shape, a delay on a pair that is not an edge (or on the
        diagonal), a ``{(receiver, sender): d}`` naming unknown agents,
        and, given the sample step `h`, a noise bandwidth above the
        Nyquist frequency ``1 / (2 h)``.  `where` prefixes the items
        (``communication.`` in a scenario)."""
        p = Problems("Communication", SettingsError, "communication")
        communication_problems(p, self, network.topology, h, where)
        p.raise_if_any()

    def delays(self, topology: Topology) -> npt.NDArray[np.int64]:
        """The (N, N) integer delays of `topology`'s edges (0 elsewhere);
        the values are checked (`check`).  A sparse topology (`Topology`
        ``sparse``) is read edge by edge."""
        N = topology.N
        d = self.delay
        if isinstance(d, dict):
            D = np.zeros((N, N), dtype=np.int64)
            names = list(topology.names)
            for (rcv, snd), v in d.items():
                D[names.index(rcv), names.index(snd)] = int(v)
            return D
        D = np.asarray(d, dtype=float)
        if D.ndim == 0:
            out = np.zeros((N, N), dtype=np.int64)
            rows, cols = _edges(topology)
            out[rows, cols] = int(D)
            return out
        return D.astype(np.int64)


def checked_communication(communication, network, h):
    """`communication` (a `Communication`, or None for ideal messages)
    checked for `network` at the sample step `h` (`Communication.check`);
    anything else is refused."""
    if communication is None:
        return None
    if not isinstance(communication, Communication):
        raise SettingsError(
            f"`communication` must be a masndo.Communication (or None for "
            f"ideal messages), got {communication!r}")
    communication.check(network, h=h)
    return communication


def _edges(top):
    """``(rows, cols)``: the edges (i, j), ``a_ij > 0`` and ``i != j``, of
    `top` (dense or sparse)."""
    rows, cols, w = nonzeros(top.A)
    keep = (w > 0) & (rows != cols)
    return np.asarray(rows[keep], dtype=np.int64), np.asarray(
        cols[keep], dtype=np.int64)


def communication_problems(p, c, topology=None, h=None, where=""):
    """Add to `p` (a `masndo.problems.Problems`) every problem of `c` (a
    `Communication`, or any object with its fields, as a scenario's
    ``[communication]`` table): its values, and with `topology` (a
    `Topology` or `Schedule`: its union's edges) and the step `h` what
    needs them.  `where` prefixes the items."""
    _value_problems(p, c, where)
    if topology is not None:
        _delay_problems(p, c, getattr(topology, "union", topology), where)
    bw = c.noise_bandwidth
    if h is not None and is_number(bw) and bw > 0.5 / h * (1 + 1e-12):
        p.add(f"{where}noise_bandwidth", f"must be at most the Nyquist "
              f"frequency 1 / (2 h) = {0.5 / h:g} Hz of the step h = "
              f"{h:g} s", bw, "give a lower corner frequency, or leave it "
              "out for white noise at the sample rate")


def _delay_problems(p, c, top, where):
    """The problems of `c`'s delays on the graph `top` (dense or sparse:
    ``A[i, j]`` reads one weight of either)."""
    A = top.A
    N, names = top.N, list(top.names)
    d = c.delay
    key = f"{where}delay"
    if isinstance(d, dict):
        for pair, v in d.items():
            if not (isinstance(pair, tuple) and len(pair) == 2):
                continue            # reported by _value_problems
            rcv, snd = pair
            bad = [nm for nm in (rcv, snd) if nm not in names]
            if bad:
                p.add(f"{key}[{pair!r}]", f"names agents that are not "
                      f"in the network (agents: {', '.join(names)})",
                      Found(", ".join(map(str, bad))))
                continue
            i, j = names.index(rcv), names.index(snd)
            if v != 0 and (i == j or not A[i, j] > 0):
                p.add(f"{key}[({rcv!r}, {snd!r})]", f"is a delay on a "
                      f"pair that is not an edge ({rcv} does not "
                      f"receive from {snd}: a_ij = 0)", v,
                      "give delays on edges only (a_ij > 0)")
        return
    D = np.asarray(d, dtype=object)
    if D.ndim == 0:
        return
    if D.shape != (N, N):
        p.add(key, f"must be one number or an N x N array (N = {N}), "
              f"entry ij the delay of what agent i receives from j",
              Found(f"an array of shape {D.shape}"))
        return
    for i, j in np.argwhere(D != 0):        # only the nonzero entries
        v = D[i, j]
        if _is_int(v) and (i == j or not A[i, j] > 0):
            p.add(f"{key}[{i}][{j}]", f"is a delay on a pair that "
                  f"is not an edge ({names[i]} does not receive "
                  f"from {names[j]}: a_ij = 0)", v,
                  "set it to 0 (delays on edges only)")


def _is_int(v):
    return isinstance(v, (int, np.integer)) and not isinstance(
        v, (bool, np.bool_))


def _value_problems(p, c, where):
    """The problems of `c`'s values alone (no network)."""
    d = c.delay
    key = f"{where}delay"
    if isinstance(d, dict):
        for pair, v in d.items():
            if not (isinstance(pair, tuple) and len(pair) == 2
                    and all(isinstance(s, str) for s in pair)):
                p.add(f"{key}[{pair!r}]", "must be keyed by (receiver, "
                      "sender) agent names", Found(repr(pair)))
            if not (_is_int(v) and v >= 0):
                p.add(f"{key}[{pair!r}]", "must be an integer >= 0 (samples "
                      "of delay)", v)
    else:
        D = np.asarray(d, dtype=object)
        if D.ndim not in (0, 2):
            p.add(key, "must be an integer >= 0, an N x N array of them or "
                  "a {(receiver, sender): d} dict",
                  Found(f"an array of shape {D.shape}"))
        else:
            for idx in np.ndindex(D.shape):
                v = D[idx]
                if not (_is_int(v) and v >= 0):
                    at = "".join(f"[{k}]" for k in idx)
                    p.add(f"{key}{at}", "must be an integer >= 0 (samples "
                          "of delay; negative delays are not causal)", v)
    loss = c.loss
    if not (is_number(loss) and 0 <= loss < 1):
        p.add(f"{where}loss", "must be a probability in [0, 1) (1 would "
              "lose every message)", loss)
    if not (is_number(c.noise) and c.noise >= 0):
        p.add(f"{where}noise", "must be a standard deviation >= 0", c.noise)
    bw = c.noise_bandwidth
    if bw is not None and not (is_number(bw) and bw > 0):
        p.add(f"{where}noise_bandwidth", "must be a frequency > 0 (Hz), or "
              "None for white noise", bw)
    if c.trigger is not None and not (is_number(c.trigger)
                                      and c.trigger >= 0):
        p.add(f"{where}trigger", "must be a threshold >= 0, or None to send "
              "at every sample", c.trigger)
    if not (is_number(c.trigger_rel) and c.trigger_rel >= 0):
        p.add(f"{where}trigger_rel", "must be a relative threshold >= 0",
              c.trigger_rel)
    elif c.trigger_rel > 0 and c.trigger is None:
        p.add(f"{where}trigger_rel", "needs `trigger` (the absolute "
              "threshold; 0 for a relative one alone)", c.trigger_rel)
    if not (_is_int(c.seed) and c.seed >= 0):
        p.add(f"{where}seed", "must be an integer >= 0", c.seed)


# -- seeded draws ---------------------------------------------------------------

def _rng(seed, stream, i, j, chunk):
    return np.random.default_rng(np.random.SeedSequence(
        int(seed), spawn_key=(stream, int(i), int(j), int(chunk))))


def loss_draws(seed, i, j, K):
    """The uniform draws ``U_k`` in [0, 1) of edge (receiver `i`, sender
    `j`, agent indices) for samples ``0 .. K-1``: the message arriving at
    sample k is lost when ``U_k < loss``.  Chunk c (samples ``c CHUNK ..``)
    comes from ``numpy.random.default_rng(SeedSequence(seed, spawn_key=(0,
    i, j, c))).random(CHUNK)``."""
    chunks = -(-int(K) // CHUNK)
    out = [_rng(seed, _LOSS_STREAM, i, j, c).random(CHUNK)
           for c in range(chunks)]
    return np.concatenate(out)[:K] if out else np.zeros(0)


def noise_sequence(seed, i, j, K, size, std, bandwidth=None, h=None):
    """The noise of edge (receiver `i`, sender `j`) at samples
    ``0 .. K-1``, shape (K, size).

    White (``bandwidth`` None): ``n_k = std w_k``.  Band-limited: the
    one-pole low-pass

        n_0 = std w_0,   n_k = a n_{k-1} + std sqrt(1 - a^2) w_k,
        a = exp(-2 pi bandwidth h),

    the exact sampling at step h of an Ornstein-Uhlenbeck process of corner
    frequency `bandwidth` (Hz): stationary from the start, standard
    deviation `std`, autocorrelation ``a^|k|``.  ``w_k`` are independent
    standard normal draws; chunk c from ``default_rng(SeedSequence(seed,
    spawn_key=(1, i, j, c))).standard_normal((CHUNK, size))``.
    """
    chunks = -(-int(K) // CHUNK)
    w = [_rng(seed, _NOISE_STREAM, i, j, c).standard_normal((CHUNK, size))
         for c in range(chunks)]
    w = np.concatenate(w)[:K] if w else np.zeros((0, size))
    if bandwidth is None or K == 0:
        return std * w
    from scipy.signal import lfilter
    a = math.exp(-2.0 * math.pi * bandwidth * h)
    b = std * math.sqrt(1.0 - a * a)
    n = np.empty_like(w)
    n[0] = std * w[0]
    if K > 1:
        n[1:] = lfilter([b], [1.0, -a], w[1:], axis=0,
                        zi=(a * n[0])[None, :])[0]
    return n


class _Draws:
    """The loss draws and noise of one edge, generated a chunk at a time
    as the run reaches them (the same values as `loss_draws` and
    `noise_sequence` for the whole run)."""

    def __init__(self, comm, i, j, size, h):
        self.comm, self.i, self.j, self.size, self.h = comm, i, j, size, h
        self._lost = np.zeros(0, dtype=bool)
        self._noise = np.zeros((0, size))

    def _extend(self, k):
        K = (k // CHUNK + 1) * CHUNK
        c = self.comm
        if c.loss > 0 and len(self._lost) <= k:
            self._lost = loss_draws(c.seed, self.i, self.j, K) < c.loss
        if c.noise > 0 and len(self._noise) <= k:
            self._noise = noise_sequence(c.seed, self.i, self.j, K,
                                         self.size, c.noise,
                                         c.noise_bandwidth, self.h)

    def lost(self, k):
        if self.comm.loss == 0:
            return False
        if len(self._lost) <= k:
            self._extend(k)
        return bool(self._lost[k])

    def noise(self, k):
        if len(self._noise) <= k:
            self._extend(k)
        return self._noise[k]


# -- the blocks -----------------------------------------------------------------

def message_edges(blocks, names):
    """``(edges, messages)`` of a loop's `blocks`: ``edges`` the sorted
    (receiver index, sender index) pairs such that a block of the receiver
    reads a signal of the sender (``A2__x1[0]``), ``messages`` ``{sender
    index: [signal, ...]}``, every signal any receiver reads from it, in
    sorted order."""
    index = {nm: k for k, nm in enumerate(names)}
    edges, messages = set(), {}
    for rcv in names:
        for sys in blocks[rcv].values():
            for lab in sys.input_labels:
                base = lab.split("[", 1)[0]
                if "__" not in base or base in LEADER_SIGNALS:
                    continue
                snd, sig = base.split("__", 1)
                if snd not in index or snd == rcv or sig.startswith(TX):
                    continue
                edges.add((index[rcv], index[snd]))
                messages.setdefault(index[snd], set()).add(
                    f"{sig}[{lab.split('[', 1)[1]}")
    return sorted(edges), {j: sorted(s, key=_signal_key)
                           for j, s in messages.items()}


def _signal_key(sig):
    base, idx = sig[:-1].split("[")
    return base, int(idx)


def attach_channels(comm, network, blocks, h):
    """Add the sender and channel blocks of `comm` to the sampled loop's
    `blocks` (``{agent: {block: sys}}``, changed in place) at step `h`.

    Returns
    -------
    dict
        The layout `message_counts` reads: ``{"senders": {agent: has a
        count state}, "channels": [(receiver, sender), ...]}``; None when
        `comm` is None or ideal (no block is added).
    """
    if comm is None or comm.ideal:
        return None
    comm.check(network, h=h)
    names = list(network.names)
    edges, messages = message_edges(blocks, names)
    D = comm.delays(network.topology)
    senders = {}
    for j, msg in messages.items():
        blocks[names[j]]["sender"] = _sender(comm, names[j], msg, h)
        senders[names[j]] = comm.trigger is not None
    active = network.active_graph
    for i, j in edges:
        blocks[names[i]][f"channel_{names[j]}"] = _channel(
            comm, names[i], names[j], i, j, messages[j], int(D[i, j]), h,
            edge_on(active, i, j))
    return {"senders": senders,
            "channels": [(names[i], names[j]) for i, j in edges]}


def _sample(t, h):
    return int(round(t / h))


def edge_on(active, i, j):
    """Whether edge (receiver `i`, sender `j`) is in the graph a switching
    network uses at time t: a function ``on(t) -> bool`` reading `active`
    (the network's `masndo.blocks.generated.ActiveGraph`, pinned by the
    sampled loop to ``Schedule.index_at(t_k)``); None for a fixed graph
    (`active` None: the edge is always there)."""
    if active is None:
        return None
    present = [bool(g.A[i, j] > 0) for g in active.schedule.graphs]
    if all(present):
        return None
    return lambda t: present[active.index(t)]


def _sender(comm, agent, msg, h):
    """Agent `agent`'s sender block (module docstring)."""
    M = len(msg)
    trig, rel = comm.trigger, comm.trigger_rel
    outputs = [TX + s for s in msg] + [f"{SENT}[0]"]

    def send(t, x, u):
        u = np.asarray(u, dtype=float)
        if trig is None or _sample(t, h) == 0:
            return u, 1.0
        last = x[:M]
        if np.max(np.abs(u - last)) > trig + rel * np.max(np.abs(u)):
            return u, 1.0
        return np.array(last, dtype=float), 0.0

    def outfcn(t, x, u, params):
        m, fire = send(t, x, u)
        return np.append(m, fire)

    if trig is None:
        sys = ct.NonlinearIOSystem(None, outfcn, inputs=list(msg),
                                   outputs=outputs, dt=h,
                                   name=block_name(agent, "sender"))
    else:
        def updfcn(t, x, u, params):
            m, fire = send(t, x, u)
            return np.append(m, x[M] + fire)

        sys = ct.NonlinearIOSystem(
            updfcn, outfcn, inputs=list(msg), outputs=outputs,
            states=[f"m_last[{k}]" for k in range(M)] + ["sent[0]"], dt=h,
            name=block_name(agent, "sender"))
    sys.direct_feedthrough = set(msg)
    return sys


def _channel(comm, rcv, snd, i, j, msg, d, h, on=None):
    """The channel block of edge (`rcv` receives from `snd`) with delay `d`
    samples (module docstring).  Its state: ``d`` slots of ``M`` values
    and a sent flag (slot 0 arrives next), the value held, the count of
    messages delivered.  `on` (`edge_on`; None: always) says whether the
    edge is in the active graph at a sample: while it is not, the channel
    delivers nothing (the receiver holds) and what the sender sends does
    not enter the queue (it goes in with sent flag 0); what entered while
    the edge was there stays in the queue and arrives at its sample if
    the edge is there then."""
    M = len(msg)
    draws = _Draws(comm, i, j, M, h)
    noisy = comm.noise > 0
    inputs = [f"{snd}__{TX}{s}" for s in msg] + [f"{snd}__{SENT}[0]"]
    outputs = [f"{snd}__{s}" for s in msg]
    H0 = d * (M + 1)                    # the held value's offset

    def receive(t, x, u):
        """``(k, held value, delivered)`` at this sample."""
        k = _sample(t, h)
        up = on is None or on(t)
        if k == 0:
            return k, np.asarray(u[:M], dtype=float), d == 0 and up
        arrival = u if d == 0 else x[:M + 1]
        if up and arrival[M] > 0.5 and not draws.lost(k):
            return k, np.asarray(arrival[:M], dtype=float), True
        return k, np.asarray(x[H0:H0 + M], dtype=float), False

    def outfcn(t, x, u, params):
        k, r, _ = receive(t, x, u)
        return r + draws.noise(k) if noisy else r

    def updfcn(t, x, u, params):
        k, r, got = receive(t, x, u)
        if d:
            queue = x[:H0] if k else np.tile(
                np.append(np.asarray(u[:M], dtype=float), 0.0), d)
            sent = u if on is None or on(t) else np.append(u[:M], 0.0)
            queue = np.concatenate([queue[M + 1:], sent])
        else:
            queue = np.zeros(0)
        return np.concatenate([queue, r, [x[H0 + M] + got]])

    states = [f"q{s}_{lab}" for s in range(d)
              for lab in [*msg, "sent[0]"]] + \
        [f"held_{lab}" for lab in msg] + ["delivered[0]"]
    sys = ct.NonlinearIOSystem(updfcn, outfcn, inputs=inputs,
                               outputs=outputs, states=states, dt=h,
                               name=block_name(rcv, f"channel_{snd}"))
    sys.direct_feedthrough = set(inputs)
    return sys


def message_counts(loop, x, samples):
    """``result.messages`` of a sampled run of `loop` after `samples`
    sample steps, `x` the loop's state then.

    Returns
    -------
    dict
        ``sent``: the messages the agents sent (one per agent with
        receivers and sample it sent at); ``possible``: what they would
        send at every sample; ``delivered``: the messages that reached a
        receiver (one per edge and arrival; on a switching network only
        on edges of the graph active at the arrival's sample, `edge_on`);
        ``by_agent``: ``{agent:
        sent}`` (0 for an agent nobody reads); ``edges``: the edges that
        carry messages; ``samples``: the sample steps counted (samples 0 ..
        samples-1).
    """
    net = loop.network
    names = list(net.names)
    layout = getattr(loop, "channels", None)
    if layout is None:
        edges, messages = message_edges(loop.blocks, names)
        senders = {names[j]: False for j in messages}
        channels = None
    else:
        senders, channels = layout["senders"], layout["channels"]
        edges = channels
    by_agent = {nm: 0 for nm in names}
    for agent, counted in senders.items():
        by_agent[agent] = int(round(x[loop.state_slice(
            agent, "sender")][-1])) if counted else int(samples)
    if channels is None and net.schedule is not None:
        present = [sum(bool(g.A[i, j] > 0) for i, j in edges)
                   for g in net.schedule.graphs]
        delivered = sum(present[net.schedule.index_at(k * loop.h)]
                        for k in range(int(samples)))
    elif channels is None:
        delivered = len(edges) * int(samples)
    else:
        delivered = sum(int(round(x[loop.state_slice(
            r, f"channel_{s}")][-1])) for r, s in channels)
    return {"sent": sum(by_agent.values()),
            "possible": len(senders) * int(samples),
            "delivered": delivered, "by_agent": by_agent,
            "edges": len(edges), "samples": int(samples)}
