"""Write ``protocol_hetero.npz``: a heterogeneous network's numbers from
the controllers as they were before issue 15.

DO NOT REGENERATE THE FILE FROM CHANGED CODE.  It is the independent
oracle of ``tests/test_hetero_baseline.py`` for what the shipped 3-agent
rings of ``protocol_baseline.npz`` do not exercise: non-unit edge
weights, fractional pinning, full symmetric positive definite C, non-
symmetric NDO gains L, non-zero p and Dhat0, per-agent model parameters
and agents of different models in one loop.  The numbers always come from
commit

    f3541ca  (the hand-written controllers, before issue 15)

whatever the working tree holds: the script extracts that commit with
``git archive f3541ca`` into a temporary folder, lays its top-level
``blocks/``, ``models/`` and ``fmu/`` out as ``masndo.blocks`` ... (what
the install's package-dir does), and runs its own saving part (``--save``)
in a subprocess with ``PYTHONPATH`` pointing there, from outside the
repository, checking that ``masndo`` was imported from the extracted tree.
It refuses to overwrite an existing file unless given ``--force``.

The network (`build`, imported by the test, so both sides build the same
one): 5 agents of models paper, overactuated, arm, flexible_joint, paper
(all m = 2), an undirected weighted graph (weights 0.5 .. 2.3, with one
chord), pinning h = (0.8, 0, 1.3, 0, 0), and per agent, drawn from a
seeded generator: full symmetric positive definite C^q, positive tau^q,
linear NDO gains with a non-symmetric L^q and non-zero p^q, non-zero
Dhat0, sinusoidal disturbances, x0, and the paper model's ``c`` (0.1 +
0.05 k).  Four configurations: protocol corrected / paper x NDO on / off,
under keys ``<protocol>/<ndo|no_ndo>/...``:

- ``x0``: the interconnect's initial state (``loop.initial_state()``);
- ``rhs_t``, ``rhs_x``, ``rhs_u``, ``rhs_dx``, ``rhs_y``: 5 seeded random
  points (t uniform in [0, 2], x = x0 + normal noise of scale 0.1, u
  normal of scale 0.1) and ``loop.system.dynamics`` / ``output`` there;
- ``state_labels``, ``input_labels``, ``output_labels``;
- ``run_time``, ``run_signals``, ``run_labels``: ``masndo.simulate(network,
  horizon=0.5, dt=0.05, rtol=1e-10, atol=1e-12, t_after=0.0)``, every
  agent's y, u and Dhat1..Dhatn.

``meta/commit``, ``meta/date`` and ``meta/settings`` say when and how.

Run from the repository root: ``python tests/data/make_hetero_baseline.py``.
"""

import datetime
import json
import os
import shutil
import subprocess
import sys
import tempfile
import zlib

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
OUT = os.path.join(HERE, "protocol_hetero.npz")
COMMIT = "f3541ca"
PROTOCOLS = ("corrected", "paper")
NDO = (True, False)
N_POINTS = 5
RUN = dict(horizon=0.5, dt=0.05, rtol=1e-10, atol=1e-12, t_after=0.0)
MODELS = ("paper", "overactuated", "arm", "flexible_joint", "paper")
EDGES = ((0, 1, 0.5), (1, 2, 1.7), (2, 3, 2.3), (3, 4, 0.9), (4, 0, 1.4),
         (1, 3, 0.6))
PINNING = (0.8, 0.0, 1.3, 0.0, 0.0)


def config_key(protocol, ndo):
    return f"{protocol}/{'ndo' if ndo else 'no_ndo'}"


def build(protocol="corrected", use_ndo=True):
    """The heterogeneous 5-agent `masndo.Network` (the same numbers on
    every call; written against the API both before and after issue 15).
    """
    import masndo
    from masndo.blocks import LinearGain, Sinusoid, SumOfSinusoids
    from masndo.models import get_model
    rng = np.random.default_rng(20261218)
    N = len(MODELS)
    W = np.zeros((N, N))
    for i, j, w in EDGES:
        W[i, j] = W[j, i] = w
    leader = [SumOfSinusoids([Sinusoid(0.5, 0.5, 0.3),
                              Sinusoid(0.2, 1.1, 0.1)], offset=0.1),
              SumOfSinusoids([Sinusoid(0.4, 0.7, 1.0)])]
    agents = []
    for k, name in enumerate(MODELS):
        mdl = get_model(name)
        n, m = mdl.n, mdl.m
        C = []
        for q in range(n):
            M = rng.normal(size=(m, m))
            C.append((3.5 + q) * np.eye(m) + 0.3 * (M + M.T) / 2)
        tau = [list(rng.uniform(0.01, 0.05, size=m)) for _ in range(n - 1)]
        ndo = [LinearGain(rng.uniform(0.5, 2.0) * np.eye(m)
                          + 0.2 * rng.normal(size=(m, m)),
                          rng.normal(scale=0.2, size=m)) for _ in range(n)]
        dist = [[SumOfSinusoids([Sinusoid(rng.uniform(0.05, 0.2),
                                          rng.uniform(0.2, 1.5),
                                          rng.uniform(0.0, 3.0))])
                 for _ in range(m)] for _ in range(n)]
        Dhat0 = [list(rng.normal(scale=0.1, size=m)) for _ in range(n)]
        params = {"c": 0.1 + 0.05 * k} if name == "paper" else {}
        agents.append(masndo.Agent(
            name, x0=list(rng.normal(scale=0.2, size=n * m)), C=C, tau=tau,
            ndo=ndo, disturbance=dist, params=params, Dhat0=Dhat0))
    return masndo.Network(W, agents, leader, pinning=list(PINNING),
                          protocol=protocol, use_ndo=use_ndo)


def run_labels(result, network):
    """Every agent's y, u, Dhat1..Dhatn labels of `result`."""
    have = set(result.labels)
    out = []
    for a, ag in zip(network.names, network.agents):
        for b in ["y", "u"] + [f"Dhat{q}"
                               for q in range(1, ag.model.n + 1)]:
            k = 0
            while f"{a}_{b}[{k}]" in have:
                out.append(f"{a}_{b}[{k}]")
                k += 1
            assert k > 0, f"no output {a}_{b}[0]"
    return out


def configuration_data(protocol, ndo):
    import masndo
    key = config_key(protocol, ndo)
    rng = np.random.default_rng(zlib.crc32(key.encode()))
    net = build(protocol, ndo)
    out = {}
    with net.closed_loop() as loop:
        sysm = loop.system
        x0 = np.asarray(loop.initial_state(), dtype=float)
        T = rng.uniform(0.0, 2.0, size=N_POINTS)
        X = x0 + rng.normal(scale=0.1, size=(N_POINTS, sysm.nstates))
        U = rng.normal(scale=0.1, size=(N_POINTS, sysm.ninputs))
        DX = [np.asarray(sysm.dynamics(t, x, u), dtype=float).reshape(-1)
              for t, x, u in zip(T, X, U)]
        Y = [np.asarray(sysm.output(t, x, u), dtype=float).reshape(-1)
             for t, x, u in zip(T, X, U)]
        out.update({"x0": x0, "rhs_t": T, "rhs_x": X, "rhs_u": U,
                    "rhs_dx": np.array(DX), "rhs_y": np.array(Y),
                    "state_labels": np.array(sysm.state_labels),
                    "input_labels": np.array(sysm.input_labels),
                    "output_labels": np.array(sysm.output_labels)})
    res = masndo.simulate(net, **RUN)
    labels = run_labels(res, net)
    out.update({"run_time": np.asarray(res.time, dtype=float),
                "run_signals": np.array([res.signal(lab) for lab in labels]),
                "run_labels": np.array(labels)})
    return {f"{key}/{k}": v for k, v in out.items()}


def save(path, tree):
    """The saving part, run inside the extracted old tree."""
    import masndo
    where = os.path.realpath(os.path.dirname(masndo.__file__))
    if not where.startswith(os.path.realpath(tree) + os.sep):
        sys.exit(f"masndo imported from {where}, not from the extracted "
                 f"commit {COMMIT}")
    data = {"meta/commit": np.array(COMMIT),
            "meta/date": np.array(datetime.datetime.now(
                datetime.timezone.utc).isoformat(timespec="seconds")),
            "meta/settings": np.array(json.dumps(
                {"network": "make_hetero_baseline.build(protocol, use_ndo)",
                 "models": MODELS, "edges": EDGES, "pinning": PINNING,
                 "points": N_POINTS, "t": [0, 2], "x_noise": 0.1,
                 "u_noise": 0.1, "run": RUN}))}
    for protocol in PROTOCOLS:
        for ndo in NDO:
            data.update(configuration_data(protocol, ndo))
            print(config_key(protocol, ndo), "done", flush=True)
    np.savez_compressed(path, **data)


def extract(tmp):
    """Commit `COMMIT` laid out as an importable ``masndo`` under `tmp`;
    returns the folder to put on ``PYTHONPATH``."""
    src = os.path.join(tmp, "src")
    os.makedirs(src)
    archive = subprocess.run(["git", "archive", COMMIT], cwd=ROOT,
                             check=True, capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", src], input=archive, check=True)
    pkg = os.path.join(tmp, "pkg")
    shutil.copytree(os.path.join(src, "masndo"), os.path.join(pkg, "masndo"))
    for sub in ("blocks", "models", "fmu"):
        shutil.copytree(os.path.join(src, sub),
                        os.path.join(pkg, "masndo", sub))
    return pkg


def main(argv):
    if argv[:1] == ["--save"]:
        save(argv[1], argv[2])
        return
    if os.path.exists(OUT) and "--force" not in argv:
        sys.exit(f"{OUT} exists; it is the oracle of the code before issue "
                 f"15 and must not be regenerated (see the docstring); "
                 f"--force overwrites it")
    with tempfile.TemporaryDirectory() as tmp:
        pkg = extract(tmp)
        env = dict(os.environ, PYTHONPATH=pkg)
        subprocess.run([sys.executable, os.path.abspath(__file__), "--save",
                        OUT, pkg], cwd=tmp, env=env, check=True)
    print(f"wrote {OUT} ({os.path.getsize(OUT)} bytes) from {COMMIT}")


if __name__ == "__main__":
    main(sys.argv[1:])
