"""Direct feedthrough of blocks, and the order that evaluates a loop in one
sweep.

python-control evaluates an interconnected system's signals by sweeping
over its blocks in the order they were given, calling every block's output
function, until no input changes (`InterconnectedSystem`): a signal that
passes through k feedthrough blocks listed "backwards" costs k more sweeps
of all blocks.  Listing the blocks so that every block comes after the
blocks whose outputs it passes straight through (a topological order of the
feedthrough graph) lets one sweep compute every signal, and a second
confirm it.  The order only changes how fast python-control reaches the
same fixed point, not the values: python-control still iterates until the
inputs stop changing.

A block's direct feedthrough (the inputs its outputs depend on at the same
instant) is read from ``D`` for a `control.StateSpace`, taken from the
plant interface for a plant (its outputs are its states ``x^q`` and the
compound disturbances ``D^q``, which read only the disturbance inputs
``d^q`` at the same instant), and probed numerically for any other block:
an input is feedthrough if perturbing it changes an output at a random
point.  A probe that fails counts every input as feedthrough, which is
always safe.
"""

import warnings

import numpy as np
import control as ct

__all__ = ["direct_feedthrough", "evaluation_order"]


def direct_feedthrough(sys, plant=False, seed=0):
    """The input labels of `sys` that its outputs read at the same instant.

    Parameters
    ----------
    sys : control.InputOutputSystem
    plant : bool
        `sys` is an agent's plant: only its disturbance inputs ``d...``
        pass through (see the module docstring).
    seed : int
        Seed of the random probe point.
    """
    labels = list(sys.input_labels)
    if plant:
        return {lab for lab in labels if lab.startswith("d")}
    if isinstance(sys, ct.StateSpace):
        D = np.asarray(sys.D)
        return {lab for j, lab in enumerate(labels) if np.any(D[:, j] != 0)}
    if sys.ninputs == 0:
        return set()
    rng = np.random.default_rng(seed)
    x = rng.normal(scale=0.3, size=sys.nstates)
    u = rng.normal(scale=0.3, size=sys.ninputs)
    try:
        with warnings.catch_warnings(), np.errstate(all="ignore"):
            warnings.simplefilter("ignore")
            y0 = np.asarray(sys._out(0.1, x, u), dtype=float)
            found = set()
            for j, lab in enumerate(labels):
                du = u.copy()
                du[j] += 1e-3
                y = np.asarray(sys._out(0.1, x, du), dtype=float)
                if not (np.all(np.isfinite(y)) and np.all(np.isfinite(y0))):
                    return set(labels)
                if np.any(y != y0):
                    found.add(lab)
    except Exception:           # a block that cannot be probed: all inputs
        return set(labels)
    return found


def evaluation_order(syslist, connections, plants=()):
    """`syslist` reordered so one sweep evaluates every signal.

    Parameters
    ----------
    syslist : list of control.InputOutputSystem
    connections : list of ``[(dst system, dst input), (src system, src
        output)]``
        The loop's connections, by system name.
    plants : collection of str
        Names of the systems that are agents' plants.

    Returns
    -------
    list
        The same systems, each after the systems it reads through direct
        feedthrough; among the ready ones the earliest of `syslist` first,
        so the order changes as little as it can; ``None`` if the
        feedthrough graph has a cycle (an algebraic loop).
    """
    index = {sys.name: k for k, sys in enumerate(syslist)}
    through = {sys.name: direct_feedthrough(sys, plant=sys.name in plants)
               for sys in syslist}
    deps = {name: set() for name in index}
    for (dst, sig), (src, _) in connections:
        if sig in through[dst] and src != dst:
            deps[dst].add(src)
    users = {name: set() for name in index}
    for dst, srcs in deps.items():
        for src in srcs:
            users[src].add(dst)
    waiting = {name: len(srcs) for name, srcs in deps.items()}
    ready = sorted((index[n] for n, w in waiting.items() if w == 0))
    order = []
    while ready:
        k = ready.pop(0)
        name = syslist[k].name
        order.append(syslist[k])
        for dst in users[name]:
            waiting[dst] -= 1
            if waiting[dst] == 0:
                ready.append(index[dst])
        ready.sort()
    return order if len(order) == len(syslist) else None
