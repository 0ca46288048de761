"""Direct feedthrough of blocks, and the order that evaluates a loop in one
sweep.

python-control evaluates an interconnected system's signals by sweeping
over its blocks in the order they were given, calling every block's output
function, until no input changes (`InterconnectedSystem`): a signal that
passes through k feedthrough blocks listed "backwards" costs k more sweeps
of all blocks.  Listing the blocks so that every block comes after the
blocks whose outputs it passes straight through (a topological order of the
feedthrough graph) lets one pass compute every signal from the values
python-control's sweeps converge to (`masndo.loop.onepass.OnePass`).

A block's direct feedthrough (the inputs its outputs depend on at the same
instant) is

- read from ``D`` for a `control.StateSpace`;
- declared by the block's ``direct_feedthrough`` attribute: masndo's
  native plant (the disturbance inputs ``d^q`` only: its outputs are its
  states and ``D^q = DeltaF^q(x) + d^q``), a Model Exchange FMU block
  (from the FMU's ModelStructure), a Co-Simulation slave (none: its outputs
  are the values after the last step);
- probed numerically for masndo's other blocks (the NDOs, laws and
  message, smooth functions of their inputs): an input is feedthrough if
  perturbing it changes an output at a random point;
- every input, for a block masndo does not know (a user's own), which is
  always safe: a loop that then has a cycle is evaluated by
  python-control's own sweeps.
"""

import warnings

import numpy as np
import control as ct

from masndo import control_adapter as _ct

__all__ = ["direct_feedthrough", "evaluation_order"]


def direct_feedthrough(sys, seed=0):
    """The input labels of `sys` that its outputs read at the same instant.

    Parameters
    ----------
    sys : control.InputOutputSystem
    seed : int
        Seed of the random probe point.
    """
    labels = list(sys.input_labels)
    if isinstance(sys, ct.StateSpace):
        D = np.asarray(sys.D)
        return {lab for j, lab in enumerate(labels) if np.any(D[:, j] != 0)}
    if sys.ninputs == 0:
        return set()
    declared = _ct.fact(sys, "direct_feedthrough", inherited=True)
    if declared is not None:           # the native plant, FMU blocks
        return set(declared) & set(labels)
    if _ct.fact(sys, "jacobian_method", inherited=True) is None:
        return set(labels)          # a block masndo does not know: all
    rng = np.random.default_rng(seed)
    x = rng.normal(scale=0.3, size=sys.nstates)
    u = rng.normal(scale=0.3, size=sys.ninputs)
    try:
        with warnings.catch_warnings(), np.errstate(all="ignore"):
            warnings.simplefilter("ignore")
            y0 = np.asarray(_ct.output(sys, 0.1, x, u), dtype=float)
            found = set()
            for j, lab in enumerate(labels):
                du = u.copy()
                du[j] += 1e-3
                y = np.asarray(_ct.output(sys, 0.1, x, du), dtype=float)
                if not (np.all(np.isfinite(y)) and np.all(np.isfinite(y0))):
                    return set(labels)
                if np.any(y != y0):
                    found.add(lab)
    except Exception:           # a block that cannot be probed: all inputs
        return set(labels)
    return found


def evaluation_order(syslist, connections):
    """`syslist` reordered so one sweep evaluates every signal.

    Parameters
    ----------
    syslist : list of control.InputOutputSystem
    connections : list of ``[(dst system, dst input), (src system, src
        output)]``
        The loop's connections, by system name.

    Returns
    -------
    list
        The same systems, each after the systems it reads through direct
        feedthrough; among the ready ones the earliest of `syslist` first,
        so the order changes as little as it can; ``None`` if the
        feedthrough graph has a cycle (an algebraic loop).
    """
    index = {sys.name: k for k, sys in enumerate(syslist)}
    through = {sys.name: direct_feedthrough(sys) for sys in syslist}
    deps = {name: set() for name in index}
    for (dst, sig), (src, _) in connections:
        if sig in through[dst]:
            if src == dst:
                return None         # a block feeding itself: algebraic loop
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
