"""The design check: Eq. (11)'s gain condition and Theorem 1's conditions.

`check_design` evaluates, for a `Network`, every inequality the paper's
stability argument needs, each with its value, its threshold and whether it
holds:

- ``lambda_max(Delta)`` with ``Delta = Ltilde^{-1}`` (Lemma 2, Appendix Eq.
  A8), i.e. ``1 / lambda_min(L + H)``, and, for comparison with the number
  the paper printed (4.414 for its graph), ``lambda_max(L + I)``;
- the gain condition of Eq. (11), per agent::

      lambda_min(C_i^1) >= k_i/2 lambda_max(Delta) + (lambda_bar_i^1 + 1)/2

- the terms of ``kappa`` in Eq. (39), each required to be positive::

      lambda_min(L_i^q) > 1                 every NDO, q = 1..n
      lambda_min((Gamma_i^q)^{-1}) > 1      every filter, q = 1..n-1 (1/tau>1)
      lambda_min(C_i^q) > (lambda_bar_i^q + 1)/2,   2 <= q <= n-1
      lambda_min(C_i^n) > 1/2
      k_i > 0

  and ``kappa`` itself, the minimum of ``k``, ``lambda_min(C^q) -
  (lambda_bar^q + 1)/2``, ``lambda_min(C^n) - 1/2``, ``1/tau - 1`` and
  ``lambda_min(L^q) - 1`` over agents and levels.

``lambda_bar_i^q`` is an upper bound of ``lambda_max(G_i^q (G_i^q)^T)``
(Assumption 3).  For a constant ``G`` it is computed exactly; for a
state-dependent ``G`` it is the maximum over the states of a run (when one is
given) or over points sampled in a box around ``x0`` -- an estimate, not a
proven bound, and the report says which.

These are the conditions of the paper's proof, which is written for the
protocol as printed (``paper``); they are reported for any network, whatever
its protocol, except that Eq. (11), which couples ``z1`` through the graph as
the ``paper`` and ``corrected`` laws do, is reported as not applicable
(``holds`` None, "n/a") for any other protocol.

Directed graphs and schedules.  Theorem 1 and Lemma 2 assume a fixed
undirected graph (``L + H`` symmetric positive definite).  For a directed
graph Eq. (11) is not evaluated (its ``lambda_max(Delta)`` is the quantity
of the symmetric proof); the per-agent conditions of Eq. (39) do not
involve the graph and are reported as stated; and `graph_numbers` reports
what replaces Lemma 2: ``L + H`` nonsingular, the real parts of its
eigenvalues, and a diagonal Lyapunov certificate (`lyapunov_certificate`).
For a switching network (`masndo.loop.schedule.Schedule`) these numbers are
given per scheduled graph and for their union; Eq. (11), for an undirected
schedule, uses the largest ``lambda_max(Delta)`` over the scheduled graphs
(a condition on each graph held alone, not a proof for switching).
"""

from __future__ import annotations

import textwrap
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from masndo.blocks.gains import as_matrix
from masndo.blocks.ndo import LinearGain
from masndo.errors import SettingsError

if TYPE_CHECKING:
    import scipy.sparse as sps

    from masndo.loop.graph import Topology
    from masndo.loop.network import Network
    from masndo.loop.simulate import SimulationResult

__all__ = ["check_design", "DesignReport", "PAPER_LAMBDA_MAX_DELTA",
           "graph_numbers", "lyapunov_certificate"]

#: The value of lambda_max(Delta) printed in the paper (Section 3).
PAPER_LAMBDA_MAX_DELTA = 4.414

#: Points sampled in the box around x0 for a state-dependent G.
_BOX_SAMPLES = 2000


class DesignReport:
    """The outcome of `check_design`.

    `check_design` makes it; each parameter is kept as the attribute of
    the same name (`graphs` as a list of dicts).  ``report.holds`` is True
    when every condition holds (those not applicable aside), `failed`
    lists those that do not; `to_text` (``str(report)``) is a readable
    table, `to_dict` a JSON-serialisable dict.

    Parameters
    ----------
    conditions : list of dict
        One per inequality, with keys ``name`` (the inequality, in words),
        ``agent`` (name, or None for a network-wide condition), ``level``
        (q, or None), ``value``, ``threshold``, ``holds`` (bool; None
        for a condition that does not apply to the network, e.g. Eq. 11
        for a protocol without the paper's neighbour coupling) and
        ``note`` (str, possibly empty).
    lambda_max_delta : float or None
        ``lambda_max(Ltilde^{-1}) = 1 / lambda_min(L + H)`` (for a schedule
        the largest over its graphs, inf if one of them does not reach
        every agent alone); None for a directed graph.
    lambda_max_L_plus_I : float or None
        ``lambda_max(L + I)``, what the paper printed as lambda_max(Delta)
        (None for a directed graph or a schedule).
    eigenvalues_Ltilde : list of float or None
        The eigenvalues of ``L + H``, ascending (None for a directed graph
        or a schedule; see `graphs`).
    explanation : str
        Why the two numbers above differ.
    kappa : float
        The ``kappa`` of Eq. (39) (must be > 0).
    k : list of float
        The ``k_i`` used, one per agent.
    lambda_bar : list of dict
        ``lambda_bar_i^q`` per agent and level, with ``method``.
    protocol : str or None, optional
        The network's protocol.
    use_ndo : bool, optional
        Whether the network's agents run the NDO.
    graphs : sequence of dict, optional
        `graph_numbers` of the graph, or of every scheduled graph and then
        their union, each with a ``label``; empty for a fixed undirected
        graph (whose numbers are the ones above).
    applies : str, optional
        Which of Theorem 1's conditions apply to this graph (empty for a
        fixed undirected graph: all of them).

    Examples
    --------
    >>> import masndo
    >>> from masndo.analysis.design import check_design
    >>> report = check_design(masndo.load_scenario("paper").network)
    >>> report
    <DesignReport holds=False kappa=-0.2 lambda_max_delta=5.7834>
    >>> len(report.conditions), len(report.failed())
    (25, 9)
    >>> report.failed()[0]["name"], report.failed()[0]["value"]
    ('Thm1: lmin(L^q) > 1 (NDO)', 0.8)
    >>> report.to_dict()["holds"]
    False
    >>> print(str(report).splitlines()[-1])
    kappa = -0.2; 9 of 25 conditions do NOT hold.
    """

    def __init__(self, conditions: list[dict[str, Any]],
                 lambda_max_delta: float | None,
                 lambda_max_L_plus_I: float | None,
                 eigenvalues_Ltilde: list[float] | None, explanation: str,
                 kappa: float, k: list[float],
                 lambda_bar: list[dict[str, Any]],
                 protocol: str | None = None, use_ndo: bool = True,
                 graphs: Sequence[Mapping[str, Any]] = (),
                 applies: str = "") -> None:
        self.conditions = conditions
        self.graphs = [dict(g) for g in graphs]
        self.applies = applies
        self.lambda_max_delta = lambda_max_delta
        self.lambda_max_L_plus_I = lambda_max_L_plus_I
        self.eigenvalues_Ltilde = eigenvalues_Ltilde
        self.explanation = explanation
        self.kappa = kappa
        self.k = k
        self.lambda_bar = lambda_bar
        self.protocol = protocol
        self.use_ndo = use_ndo

    @property
    def holds(self) -> bool:
        """True when every condition holds (those not applicable aside)."""
        return all(c["holds"] is not False for c in self.conditions)

    def failed(self) -> list[dict[str, Any]]:
        """The conditions that do not hold (not those not applicable)."""
        return [c for c in self.conditions if c["holds"] is False]

    def to_dict(self) -> dict[str, Any]:
        """A JSON-serialisable dict of everything in the report."""
        return {
            "holds": self.holds,
            "lambda_max_delta": self.lambda_max_delta,
            "lambda_max_L_plus_I": self.lambda_max_L_plus_I,
            "paper_lambda_max_delta": PAPER_LAMBDA_MAX_DELTA,
            "eigenvalues_Ltilde": None if self.eigenvalues_Ltilde is None
            else list(self.eigenvalues_Ltilde),
            "explanation": self.explanation,
            "kappa": self.kappa,
            "k": list(self.k),
            "lambda_bar": [dict(d) for d in self.lambda_bar],
            "protocol": self.protocol,
            "use_ndo": self.use_ndo,
            "conditions": [dict(c) for c in self.conditions],
            "graphs": [dict(g) for g in self.graphs],
            "applies": self.applies,
        }

    def to_text(self) -> str:
        """A readable table of the report."""
        lines = [
            "Design check (Eq. 11 and Theorem 1, kappa > 0 in Eq. 39)",
            f"  network: protocol {self.protocol!r}, NDO "
            f"{'on' if self.use_ndo else 'off'}; the conditions are those of "
            f"the paper's proof",
            "  (written for its printed protocol, 'paper').",
        ]
        if self.lambda_max_delta is not None:
            lines.append(f"  lambda_max(Delta) = 1/lambda_min(L+H) = "
                         f"{self.lambda_max_delta:.4f}")
        if self.lambda_max_L_plus_I is not None:
            lines.append(f"  lambda_max(L + I)                   = "
                         f"{self.lambda_max_L_plus_I:.4f}   (the paper "
                         f"printed {PAPER_LAMBDA_MAX_DELTA} as "
                         f"lambda_max(Delta))")
        lines += ["  " + s for s in _wrap(self.explanation, 76)]
        if self.applies:
            lines += ["  " + s for s in _wrap(self.applies, 76)]
        if self.graphs:
            lines += _graph_table(self.graphs)
        lines.append("  lambda_bar (upper bound of lambda_max(G G^T)):")
        for lb in self.lambda_bar:
            lines.append(f"    {lb['agent']} q={lb['level']}: "
                         f"{lb['value']:.4g}  ({lb['method']})")
        rows = [("condition", "agent", "q", "value", "threshold", "holds")]
        for c in self.conditions:
            rows.append((c["name"], c["agent"] or "-",
                         "-" if c["level"] is None else str(c["level"]),
                         _num(c["value"]), _num(c["threshold"]),
                         "n/a" if c["holds"] is None else
                         "yes" if c["holds"] else "NO"))
        widths = [max(len(r[j]) for r in rows) for j in range(6)]
        fmt = "  ".join(f"{{:<{w}}}" if j < 3 else f"{{:>{w}}}"
                        for j, w in enumerate(widths))
        lines.append("")
        lines.append("lmin, lmax: smallest, largest eigenvalue; lbar: "
                     "lambda_bar above.")
        lines.append(fmt.format(*rows[0]))
        lines.append("  ".join("-" * w for w in widths))
        lines += [fmt.format(*r) for r in rows[1:]]
        notes = [(c["name"], c["agent"], c["note"]) for c in self.conditions
                 if c["note"]]
        seen = set()
        if notes:
            lines.append("")
            lines.append("Notes:")
            for name, agent, note in notes:
                if note in seen:
                    continue
                seen.add(note)
                lines += ["  " + s for s in _wrap(f"- {name}: {note}", 76)]
        lines.append("")
        failed = self.failed()
        lines.append(f"kappa = {self.kappa:.4g}; " + (
            "all conditions hold." if not failed else
            f"{len(failed)} of {len(self.conditions)} conditions do NOT "
            f"hold."))
        return "\n".join(lines)

    def __str__(self) -> str:
        return self.to_text()

    def __repr__(self) -> str:
        lmd = "-" if self.lambda_max_delta is None \
            else f"{self.lambda_max_delta:.4f}"
        return (f"<DesignReport holds={self.holds} kappa={self.kappa:.4g} "
                f"lambda_max_delta={lmd}>")


def check_design(network: Network, k: float | Sequence[float] = 2.0,
                 result: SimulationResult | None = None, box: float = 1.0,
                 samples: int = _BOX_SAMPLES, seed: int | None = 0
                 ) -> DesignReport:
    """Check the gain condition of Eq. (11) and the conditions of Theorem 1.

    Parameters
    ----------
    network : Network
        The network to check (its graph, agents' gains, filters and NDOs).
    k : float or sequence of float, optional
        The ``k_i`` of Eq. (11), one for all agents or one per agent;
        the paper uses ``k_i = 2``.
    result : SimulationResult, optional
        A run of this network.  When given, ``lambda_bar_i^q`` of a
        state-dependent ``G_i^q`` is the maximum of ``lambda_max(G G^T)`` over
        the run's states; otherwise over `samples` points drawn uniformly in
        the box ``x0 +- box`` (plus ``x0`` itself).
    box : float, optional
        Half-width of that box, in the units of each state.
    samples : int, optional
        Number of points sampled in the box.
    seed : int or None, optional
        Seed of the sampling (the check is deterministic).

    Returns
    -------
    DesignReport
        Every condition with its value, threshold and whether it holds.

    Raises
    ------
    SettingsError
        Listing every bad setting: `k` neither a number nor one finite
        value per agent, `box` not finite or negative, `samples` negative.

    Notes
    -----
    For a `NonlinearGain` observer, ``L = dP/dx`` is evaluated at ``x0``.
    Without the NDO (``use_ndo=False``) every estimate is zero, which is the
    observer of Eq. (28) with ``L = 0``; the NDO conditions then fail.

    Examples
    --------
    >>> import masndo
    >>> from masndo.analysis.design import check_design
    >>> report = check_design(masndo.load_scenario("paper").network)
    >>> print(f"{report.lambda_max_delta:.4f} {report.kappa:.3g}")
    5.7834 -0.2
    >>> eq11 = report.conditions[0]
    >>> eq11["name"], eq11["value"], eq11["holds"]
    ('Eq.11: lmin(C^1) >= k/2 lmax(Delta) + (lbar^1+1)/2', 100.0, True)
    >>> print(f"{eq11['threshold']:.4g}")
    6.783

    One ``k_i`` per agent, and a bad setting:

    >>> network = masndo.load_scenario("paper").network
    >>> report = check_design(network, k=[1.0, 2.0, 3.0, 4.0])
    >>> [f"{c['threshold']:.4g}" for c in report.conditions
    ...  if c["name"].startswith("Eq.11")]
    ['3.892', '6.783', '9.675', '12.57']
    >>> check_design(network, box=-1.0)
    Traceback (most recent call last):
    ...
    masndo.errors.SettingsError: `box` must be a finite number >= 0, got -1.0
    """
    # (``Ltilde`` and ``laplacian`` are scipy sparse when ``top.sparse``)
    top: Any = network.topology
    N = top.N
    k_arr = np.broadcast_to(np.asarray(k, dtype=float), (N,)) \
        if np.ndim(k) == 0 else np.asarray(k, dtype=float)
    problems = []
    if k_arr.shape != (N,):
        problems.append(f"`k` must be a number or one value per agent "
                        f"(length {N}), got shape {k_arr.shape}; e.g. "
                        f"check_design(network, k=2.0)")
    elif not np.all(np.isfinite(k_arr)):
        problems.append(f"`k` must be finite, got {k_arr.tolist()}")
    if not (np.isfinite(box) and box >= 0):
        problems.append(f"`box` must be a finite number >= 0, got {box!r}")
    if int(samples) < 0:
        problems.append(f"`samples` must be >= 0, got {samples!r}")
    if problems:
        raise SettingsError(problems, header=None if len(problems) == 1
                            else f"check_design: {len(problems)} bad "
                                 f"settings:")

    schedule = getattr(network, "schedule", None)
    graphs, applies = [], ""
    eig = lmax_LI = lmax_delta = None
    paper_graph = False
    if schedule is not None:
        graphs = [{"label": f"schedule[{s}] (from t = {t:g})",
                   **graph_numbers(g)}
                  for s, (t, g) in enumerate(zip(schedule.times,
                                                 schedule.graphs))]
        graphs.append({"label": "union", **graph_numbers(top)})
        applies = _SCHEDULE_APPLIES
        if not top.directed:
            per = [g["lambda_max_delta"] for g in graphs[:-1]]
            lmax_delta = np.inf if None in per else float(max(per))
            worst = [g["label"] for g in graphs[:-1]
                     if g["lambda_max_delta"] is None]
            explanation = (
                "lambda_max(Delta) = 1/lambda_min(L + H) is taken as the "
                "largest over the scheduled graphs (Eq. 11 for each graph "
                "held alone): " + ", ".join(
                    f"{g['label']}: " + ("inf (not every agent reached)"
                                         if g["lambda_max_delta"] is None
                                         else f"{g['lambda_max_delta']:.4f}")
                    for g in graphs[:-1]) + "." + (
                    f" {', '.join(worst)} alone leave L + H singular, so "
                    f"Eq. 11 cannot hold." if worst else ""))
        else:
            explanation = _DIRECTED_EXPLAIN
    elif top.directed:
        graphs = [{"label": "graph", **graph_numbers(top)}]
        applies = _DIRECTED_APPLIES
        explanation = _DIRECTED_EXPLAIN
    else:
        if top.sparse:          # a large graph: the extreme eigenvalues
            from scipy.sparse.linalg import eigsh
            eig = eigsh(top.Ltilde.tocsc(), k=1, sigma=0.0, which="LM",
                        return_eigenvectors=False)
            lmax_LI = float(eigsh(top.laplacian.tocsc(), k=1, which="LA",
                                  return_eigenvectors=False)[0]) + 1.0
        else:
            eig = np.linalg.eigvalsh(top.Ltilde)
            lmax_LI = float(np.linalg.eigvalsh(top.laplacian
                                               + np.eye(N)).max())
        lmax_delta = float(1.0 / eig.min())
        explanation = _explain(lmax_delta, lmax_LI, eig)
        paper_graph = abs(lmax_LI - PAPER_LAMBDA_MAX_DELTA) < 5e-4

    conds, lbars, kappa_terms = [], [], []
    protocol = getattr(network, "protocol", None)
    coupled = protocol in _DSC_PROTOCOLS    # z1 coupled through the graph

    def add(name, agent, level, value, threshold, holds, note=""):
        conds.append({"name": name, "agent": agent, "level": level,
                      "value": float(value), "threshold": float(threshold),
                      "holds": None if holds is None else bool(holds),
                      "note": note})

    if graphs:                  # what replaces Lemma 2: of the union
        g = graphs[-1]
        what = "the union of the scheduled graphs" if schedule is not None \
            else "the directed graph"
        add("graph: L + H nonsingular (every agent reached)", None, None,
            g["N"] - len(g["unreached"]), g["N"], g["nonsingular"],
            f"of {what}; value: agents reached, threshold: N")
        if g["min_re_eig"] is not None:
            add("graph: min Re eig(L + H) > 0", None, None, g["min_re_eig"],
                0.0, g["min_re_eig"] > 0, f"of {what}")
        lam = g["lyapunov_min_eig"]
        add("graph: lmin(P(L+H) + (L+H)^T P) > 0, P = diag(p/q) > 0", None,
            None, np.nan if lam is None else lam, 0.0,
            lam is not None and lam > 0,
            f"of {what}; q = (L+H)^-1 1, p = (L+H)^-T 1" + (
                "" if lam is not None else ": no certificate (L + H is not "
                "a nonsingular M-matrix)"))

    rng = np.random.default_rng(seed)
    ag: Any                         # a resolved `Agent`: a model, arrays
    for i, (name, ag) in enumerate(zip(top.names, network.agents)):
        model = ag.model
        n, m = model.n, model.m
        cm = model.compile(ag.params)
        states = _states(result, name, ag, n, m, box, int(samples), rng)
        lbar = {}
        for q in range(1, n):
            val, method = _lambda_bar(model, cm, q, states, result, box,
                                      int(samples))
            lbar[q] = val
            lbars.append({"agent": name, "level": q, "value": val,
                          "method": method})
        Cmin = [float(np.linalg.eigvalsh(as_matrix(c, m, f"C^{q + 1}")).min())
                for q, c in enumerate(ag.C)]
        ki = float(k_arr[i])
        # Eq. (11): the graph-coupled gain condition of the paper's z1
        if lmax_delta is not None:
            thr = ki / 2 * lmax_delta + (lbar[1] + 1) / 2
            thr_paper = ki / 2 * PAPER_LAMBDA_MAX_DELTA + (lbar[1] + 1) / 2
            add("Eq.11: lmin(C^1) >= k/2 lmax(Delta) + (lbar^1+1)/2", name,
                1, Cmin[0], thr, Cmin[0] >= thr if coupled else None,
                _EQ11_NA.format(protocol=protocol) if not coupled else
                f"with the paper's printed lambda_max(Delta) = "
                f"{PAPER_LAMBDA_MAX_DELTA} the threshold would be "
                f"{thr_paper:.4g}" if paper_graph else
                "the largest lambda_max(Delta) over the scheduled graphs"
                if schedule is not None else "")
        # Theorem 1: the NDO terms
        for q in range(1, n + 1):
            if network.use_ndo:
                gain = ag.ndo[q - 1]
                L = np.asarray(gain.L(ag.x0[:q * m]), dtype=float)
                # (Dtilde^T L Dtilde >= lambda_min of L's symmetric part)
                Lmin = float(np.linalg.eigvalsh((L + L.T) / 2).min())
                note = ("" if isinstance(gain, LinearGain) else
                        "L = dP/dx evaluated at x0 (a NonlinearGain)")
                if Lmin <= 1 and isinstance(gain, LinearGain):
                    note = ("Eq. 39 needs lambda_min(L^q) > 1 strictly "
                            "(Table 1's L = 0.8 I and L = I fail this)")
            else:
                Lmin = 0.0
                note = ("no NDO (use_ndo=False): Dhat = 0, the observer of "
                        "Eq. 28 with L = 0")
            add("Thm1: lmin(L^q) > 1 (NDO)", name, q, Lmin, 1.0,
                Lmin > 1.0, note)
            kappa_terms.append(Lmin - 1.0)
        # the filters
        for q in range(1, n):
            tau = np.asarray(ag.tau[q - 1], dtype=float)
            inv = float(1.0 / tau.max())          # lambda_min(Gamma^{-1})
            add("Thm1: lmin(Gamma^-1) = 1/tau > 1 (filter)", name, q, inv,
                1.0, inv > 1.0)
            kappa_terms.append(inv - 1.0)
        # the intermediate levels
        for q in range(2, n):
            thr = (lbar[q] + 1) / 2
            add("Thm1: lmin(C^q) > (lbar^q+1)/2", name, q,
                Cmin[q - 1], thr, Cmin[q - 1] > thr)
            kappa_terms.append(Cmin[q - 1] - thr)
        add("Thm1: lmin(C^n) > 1/2", name, n, Cmin[n - 1], 0.5,
            Cmin[n - 1] > 0.5)
        kappa_terms.append(Cmin[n - 1] - 0.5)
        add("Thm1: k > 0", name, None, ki, 0.0, ki > 0)
        kappa_terms.append(ki)
    kappa = float(min(kappa_terms))
    add("Thm1: kappa > 0 (Eq. 39)", None, None, kappa, 0.0, kappa > 0,
        "kappa = min{k, lambda_min(C^q) - (lambda_bar^q+1)/2, "
        "lambda_min(C^n) - 1/2, 1/tau - 1, lambda_min(L^q) - 1}")
    applies = " ".join(filter(None, [applies, _outside(network)]))
    return DesignReport(conds, lmax_delta, lmax_LI,
                        None if eig is None else [float(e) for e in eig],
                        explanation, kappa, [float(v) for v in k_arr], lbars,
                        protocol=getattr(network, "protocol", None),
                        use_ndo=bool(getattr(network, "use_ndo", True)),
                        graphs=graphs, applies=applies)


def _outside(network):
    """What of `network` Theorem 1 does not cover besides its graph: a
    protocol other than the DSC laws of the paper (``paper`` as printed,
    ``corrected``), and saturated inputs; '' if nothing."""
    out = []
    protocol = getattr(network, "protocol", None)
    if protocol not in _DSC_PROTOCOLS:
        out.append(f"The protocol {protocol!r} is not the paper's: Theorem 1 "
                   f"is not proved for it, and its conditions are reported "
                   f"as stated for the NDO and DSC gains it shares; the "
                   f"graph-coupled Eq. 11 is not applicable (n/a).")
    names = getattr(network, "names", [])
    sat = [nm for nm, ag in zip(names, getattr(network, "agents", []))
           if getattr(ag, "u_max", None) is not None]
    if sat:
        out.append(f"Agents {sat} saturate their inputs (u_max): Theorem 1 "
                   f"assumes an unbounded input, so it does not cover them.")
    return " ".join(out)


#: The protocols whose first-level error z1 is coupled through the graph as
#: in the paper's proof (Eq. 11's lambda_max(Delta)); None: a network
#: without a protocol name, checked as the paper's.
_DSC_PROTOCOLS = (None, "paper", "corrected")

#: The note of Eq. 11 for any other protocol.
_EQ11_NA = ("not applicable: the protocol {protocol!r} does not couple z1 "
            "through the graph as the paper's laws do, so lambda_max(Delta) "
            "plays no part; the value and threshold are shown for reference "
            "only")


def lyapunov_certificate(M: npt.ArrayLike | sps.sparray | sps.spmatrix
                         ) -> tuple[npt.NDArray[np.float64], float] | None:
    """A positive diagonal P with ``P M + M^T P`` positive definite, for a
    nonsingular M-matrix `M` (such as ``L + H`` of a graph in which every
    agent is reached from the leader).

    The construction is ``q = M^{-1} 1``, ``p = M^{-T} 1`` (both > 0 for a
    nonsingular M-matrix) and ``P = diag(p_i / q_i)``; the result is then
    verified: the smallest eigenvalue of the symmetric ``P M + M^T P``.

    Parameters
    ----------
    M : array_like (N, N) or scipy sparse array
        A Z-matrix (off-diagonal entries <= 0).

    Returns
    -------
    (P, min_eig) or None
        ``P`` the diagonal of P (shape (N,)), ``min_eig`` the smallest
        eigenvalue of ``P M + M^T P`` (> 0 when P is a certificate); None
        when `M` is singular or q or p has an entry <= 0 (no certificate
        of this form: M is not a nonsingular M-matrix).

    Raises
    ------
    masndo.errors.DimensionError
        If `M` is not a square matrix of numbers.

    Examples
    --------
    >>> import numpy as np
    >>> from masndo.analysis.design import lyapunov_certificate
    >>> P, min_eig = lyapunov_certificate(np.array([[2.0, -1.0],
    ...                                             [-1.0, 2.0]]))
    >>> P, min_eig
    (array([1., 1.]), 2.0)
    >>> print(lyapunov_certificate(np.array([[1.0, -1.0], [-1.0, 1.0]])))
    None
    """
    import scipy.sparse as sps
    from masndo.errors import DimensionError
    if sps.issparse(M):
        S = sps.csc_array(M)
        shape: tuple[int, ...] = S.shape
    else:
        try:
            A = np.asarray(M, dtype=float)
        except (TypeError, ValueError):
            raise DimensionError(f"`M` must be a square matrix of numbers "
                                 f"(an array, nested lists or a scipy "
                                 f"sparse array); found {M!r}") from None
        shape = A.shape
    if len(shape) != 2 or shape[0] != shape[1] or shape[0] == 0:
        raise DimensionError(f"`M` must be a square (N, N) matrix, N >= 1; "
                             f"found shape {shape}")
    ones = np.ones(shape[0])
    try:
        if sps.issparse(M):
            from scipy.sparse.linalg import spsolve
            q, p = spsolve(S, ones), spsolve(sps.csc_array(S.T), ones)
        else:
            q, p = np.linalg.solve(A, ones), np.linalg.solve(A.T, ones)
    except (np.linalg.LinAlgError, RuntimeError):
        return None
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(p))
            and np.all(q > 0) and np.all(p > 0)):
        return None
    P = p / q
    if sps.issparse(M):
        from scipy.sparse.linalg import eigsh
        PS = sps.diags_array(P) @ S
        try:
            lam = float(eigsh((PS + PS.T).tocsc(), k=1, which="SA",
                              return_eigenvectors=False)[0])
        except Exception:               # no convergence: not verified
            return None
    else:
        PM = P[:, None] * A
        lam = float(np.linalg.eigvalsh(PM + PM.T).min())
    return P, lam


#: Graphs up to this many agents list every eigenvalue of L + H.
_LIST_EIGENVALUES = 20


def graph_numbers(topology: Topology) -> dict[str, Any]:
    """What the design check reports of a graph, directed or not.

    Parameters
    ----------
    topology : Topology
        The graph (adjacency and pinning, ``L + H`` as its ``Ltilde``).

    Returns
    -------
    dict
        ``directed``, ``N``, ``unreached`` (the agents the leader does not
        reach), ``nonsingular`` (L + H), ``min_re_eig`` and ``max_re_eig``
        (real parts of the eigenvalues of L + H), ``eigenvalues`` (``[re,
        im]`` pairs for graphs of up to 20 agents, else None),
        ``lambda_max_delta`` (undirected and nonsingular: ``1 /
        lambda_min(L + H)``, else None), ``lyapunov_P`` (the diagonal of
        the certificate P, or None) and ``lyapunov_min_eig`` (the smallest
        eigenvalue of ``P (L + H) + (L + H)^T P``, or None).

    Raises
    ------
    GraphError
        If `topology` is not a `masndo.Topology` (a network's is
        ``network.topology``; an adjacency becomes one by
        `masndo.Topology.from_graph`).  Any `Topology` gives its numbers,
        one the leader does not reach included (``nonsingular`` False).

    Examples
    --------
    >>> import masndo
    >>> from masndo.analysis.design import graph_numbers
    >>> g = graph_numbers(masndo.load_scenario("paper").network.topology)
    >>> g["directed"], g["N"], g["unreached"], g["nonsingular"]
    (False, 4, [], True)
    >>> print(f"{g['min_re_eig']:.4f} {g['lambda_max_delta']:.4f}")
    0.1729 5.7834
    >>> g["lyapunov_P"]
    [1.0, 1.0, 1.0, 1.0]
    """
    from masndo.errors import GraphError
    from masndo.loop.graph import Topology as _Topology
    if not isinstance(topology, _Topology):
        raise GraphError(f"`topology` must be a masndo.Topology (a "
                         f"network's is `network.topology`; an adjacency "
                         f"becomes one by masndo.Topology.from_graph); "
                         f"found a {type(topology).__name__}")
    M: Any = topology.Ltilde           # scipy sparse if topology.sparse
    N = topology.N
    min_re: float | None
    max_re: float | None
    if topology.sparse:
        from scipy.sparse.linalg import eigs
        try:
            lo = eigs(M.tocsc(), k=1, which="SR", return_eigenvectors=False)
            hi = eigs(M.tocsc(), k=1, which="LR", return_eigenvectors=False)
            min_re, max_re = float(lo.real.min()), float(hi.real.max())
        except Exception:               # no convergence
            min_re = max_re = None
        eig = None
    else:
        eig = np.linalg.eigvals(M)
        eig = eig[np.lexsort((eig.imag, eig.real))]
        min_re, max_re = float(eig.real.min()), float(eig.real.max())
    unreached = topology.unreached()
    # L + H is a Z-matrix: nonsingular iff every agent is reached
    nonsingular = not unreached
    cert = lyapunov_certificate(M) if nonsingular else None
    lmd = None
    if not topology.directed and nonsingular and min_re:
        lmd = float(1.0 / min_re)
    return {
        "directed": bool(topology.directed), "N": N,
        "unreached": list(unreached), "nonsingular": nonsingular,
        "min_re_eig": min_re, "max_re_eig": max_re,
        "eigenvalues": None if eig is None or N > _LIST_EIGENVALUES else
        [[float(e.real), float(e.imag)] for e in eig],
        "lambda_max_delta": lmd,
        "lyapunov_P": None if cert is None else [float(v) for v in cert[0]],
        "lyapunov_min_eig": None if cert is None else cert[1],
    }


# -- helpers ------------------------------------------------------------------

_DIRECTED_EXPLAIN = (
    "The graph is directed: L + H is not symmetric, and lambda_max(Delta) "
    "= 1/lambda_min(L + H) of Lemma 2 is not defined; Eq. 11 is not "
    "evaluated.")

_DIRECTED_APPLIES = (
    "Theorem 1 assumes an undirected graph (Lemma 2: L + H symmetric "
    "positive definite, Delta = (L + H)^-1).  Still checked as stated: the "
    "per-agent conditions of Eq. 39 (NDO lambda_min(L^q) > 1, filters 1/tau "
    "> 1, lambda_min(C^q) > (lambda_bar^q + 1)/2, lambda_min(C^n) > 1/2, "
    "k > 0, kappa > 0), which do not involve the graph.  Not applicable: "
    "Eq. 11 (lambda_max(Delta)).  In place of Lemma 2: L + H nonsingular "
    "(every agent reached from the leader), the real parts of its "
    "eigenvalues (> 0) and a diagonal Lyapunov certificate P > 0 with "
    "P(L+H) + (L+H)^T P > 0; these are the ingredients of a directed-graph "
    "argument, not a proof of Theorem 1 for this graph.")

_SCHEDULE_APPLIES = (
    "Theorem 1 assumes a fixed (undirected) graph; a switching schedule is "
    "outside it.  The per-agent conditions of Eq. 39 are checked as stated; "
    "the graph numbers are given per scheduled graph (a graph need not reach "
    "every agent alone) and for their union.")


def _graph_table(graphs):
    """The lines of the graph numbers of `DesignReport.to_text`."""
    rows = [("graph", "directed", "reached", "L+H nonsingular",
             "min Re eig", "Lyapunov min eig")]
    for g in graphs:
        rows.append((g["label"], "yes" if g["directed"] else "no",
                     f"{g['N'] - len(g['unreached'])}/{g['N']}",
                     "yes" if g["nonsingular"] else "NO",
                     _num(g["min_re_eig"]), _num(g["lyapunov_min_eig"])))
    widths = [max(len(r[j]) for r in rows) for j in range(6)]
    fmt = "  ".join(f"{{:<{w}}}" if j == 0 else f"{{:>{w}}}"
                    for j, w in enumerate(widths))
    out = ["", "L + H of each graph (P = diag(p/q), q = (L+H)^-1 1, p = "
           "(L+H)^-T 1):", "  " + fmt.format(*rows[0]),
           "  " + "  ".join("-" * w for w in widths)]
    out += ["  " + fmt.format(*r) for r in rows[1:]]
    for g in graphs:
        if g["unreached"]:
            out.append(f"  {g['label']}: not reached alone: "
                       f"{g['unreached'][:20]}")
    out.append("")
    return out

def _explain(lmax_delta, lmax_LI, eig):
    text = (f"Delta = Ltilde^-1 = (L + H)^-1 (Lemma 2), so lambda_max(Delta) "
            f"= 1/lambda_min(L + H) = 1/{eig.min():.4f} = {lmax_delta:.4f} "
            f"({'eigenvalues' if len(eig) > 1 else 'smallest eigenvalue'} "
            f"of L + H: {', '.join(f'{e:.4f}' for e in eig)}). "
            f"lambda_max(L + I) = "
            f"lambda_max(L) + 1 = {lmax_LI:.4f} is a different quantity.")
    if abs(lmax_LI - PAPER_LAMBDA_MAX_DELTA) < 5e-4:
        text += (f" The paper prints lambda_max(Delta) = "
                 f"{PAPER_LAMBDA_MAX_DELTA}; that is lambda_max(L + I) of "
                 f"this graph (for the paper's 4-node path lambda_max(L) = "
                 f"2 + sqrt(2), so lambda_max(L + I) = 3 + sqrt(2)), i.e. "
                 f"the largest eigenvalue of L + I instead of the inverse of "
                 f"the smallest eigenvalue of L + H; with H as stated the "
                 f"value is {lmax_delta:.3f}.")
    return text


def _states(result, name, ag, n, m, box, samples, rng):
    """Points at which to evaluate a state-dependent G: the run's states
    (shape (K, n*m)) or x0 and `samples` points in the box around it."""
    if result is not None:
        return np.vstack([result.agent_signal(name, f"x{q}")
                          for q in range(1, n + 1)]).T
    pts = ag.x0 + rng.uniform(-box, box, size=(samples, n * m))
    return np.vstack([ag.x0[None, :], pts])


def _is_constant(model, q):
    x, _, _, _ = model.symbols
    states = {s for xq in x for s in xq}
    return not (model.symbolic["G"][q - 1].free_symbols & states)


def _lambda_bar(model, cm, q, states, result, box, samples):
    m = model.m
    if _is_constant(model, q):
        G = cm.G(q, np.zeros(q * m))
        return (float(np.linalg.eigvalsh(G @ G.T).max()),
                "exact: G constant")
    vals = [np.linalg.eigvalsh(G @ G.T).max()
            for G in (cm.G(q, xs[:q * m]) for xs in states)]
    if result is not None:
        method = (f"max over the run's {len(states)} output times "
                  f"(G state-dependent; an estimate, not a bound)")
    else:
        method = (f"max over x0 and {samples} points sampled in x0 +- "
                  f"{box:g} (G state-dependent; an estimate, not a bound)")
    return float(max(vals)), method


def _num(v):
    if v is None:
        return "-"
    return f"{v:.4g}"


def _wrap(text, width):
    return textwrap.wrap(text, width, subsequent_indent="  ")
