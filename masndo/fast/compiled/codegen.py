"""Generated code: the fused loop's kernels, printed from the protocol's
definition, and the module that joins the groups of a loop.

`module_source` prints, for a loop's groups (one
`masndo.fast.compiled.program.GroupProgram` each, in `FusedLoop.groups`
order), ``evaluate(t, X, out, Y, work)``: the leader's signals, every
agent's messages (`Protocol.messages`), then per agent the neighbours'
aggregates ``sum_j a_ij msg_j`` from the CSR adjacency, the disturbances
and the agent's straight-line code (controller, plant, derivatives and,
when asked, outputs); around it ``rhs(t, X, out, args)``, ``outputs(t,
X, Y, yr_at, args)``, ``outputs_at``, the compiled integrator
(`integrator_source`) and its metrics variant (`metrics_source`).  Only
the loops over agents, over a row's neighbours and over the sinusoids'
terms are loops; message rows, plant rows and the leader's signals are
known when the module is printed, so everything per agent is
straight-line code on scalars.

The kernels read and write the states agent by agent: agent j's S rows
(plant, then controller) contiguous at ``off + j S + r`` in its group's
block, and the messages ``msg[i, :]``, so an agent's evaluation touches
a few contiguous streams where the fused layout's rows made about 30
(`docs/guide/performance.md`, "Kernels").  The module's entry points
(``rhs``, ``outputs``, ``outputs_at``, ``integrate``,
``integrate_metrics``) take and give the fused layout
(`masndo.fast.fused.FusedLoop`: row r of a group's agents contiguous) and
convert at their ends (``to_kernel``, ``to_fused``), so the integrator's
steps run in the kernels' layout and the states it stores are the fused
loop's.  A serial module is one function per
evaluation; a parallel one runs ``phase1_k`` / ``phase2_k`` per group
over chunks of agents on numba's threads (`kernel_source`).

Generated modules are written to a cache folder (`cache_dir`) under a
name that hashes their text and the runtime's and integrator's sources,
so numba's on-disk cache (``cache=True``) compiles each structure once
per machine, and a change of masndo or numba never reuses a stale module.
"""

import hashlib
import importlib.util
import inspect
import os
import sys
import tempfile
from pathlib import Path

import sympy as sp
from sympy.printing.pycode import pycode

from masndo.outputs import atomic_file, check_writable

__all__ = ["module_source", "load_module", "cache_dir", "kernel_source",
           "integrator_source", "INTEGRATOR_IMPORTS", "ONE_LAYOUT"]

_HERE = Path(__file__).parent


#: chunks of agents in a parallel module (several per thread, to balance)
PARALLEL_CHUNKS = 64

#: what each input kind of `GroupProgram.decode_inputs` loads, for agent
#: ``j`` (global index ``i``) of group ``{k}``; aggregates, disturbances
#: and (in a serial module) the leader's signals are computed, not loaded
_LOADS = {"state": "X[off_{k} + j * {S} + {0}]", "param": "P_{k}[j, {0}]",
          "lead": "lead[{0}, {1}]", "deg": "deg[i]", "h": "h[i]"}

#: the names a group's tuple unpacks to (`masndo.fast.compiled._pack`)
_GROUP = ("index", "off", "P", "damp", "dfreq", "dphase", "doff", "pos")

#: the common part of the arguments tuple (`masndo.fast.compiled._pack`)
_COMMON = "_msg, indptr, indices, data, deg, h, lr, lw, lp, lo"


def _code(expr):
    """A float expression in Python (``math`` functions), numba-ready."""
    return pycode(sp.sympify(expr).evalf(17) if expr.is_number else expr,
                  fully_qualified_modules=True)


def _inputs(prog, used):
    """`used` decoded (`GroupProgram.decode_inputs`), by kind."""
    out = {}
    for name, kind, idx in prog.decode_inputs(used):
        out.setdefault(kind, []).append((name, idx))
    return out


def _loads(prog, k, used, pad, lead_computed):
    """Lines loading the input symbols `used` that are loaded (states,
    parameters, graph weights and, unless `lead_computed`, the leader's
    signals) for agent j of group `k`."""
    out = []
    for name, kind, idx in prog.decode_inputs(used):
        if kind in ("nbr", "dist") or (kind == "lead" and lead_computed):
            continue
        idx = idx if isinstance(idx, tuple) else (idx,)
        out.append(f"{pad}{name} = "
                   f"{_LOADS[kind].format(*idx, k=k, S=prog.nstates)}")
    return out


def _body(lines, pad):
    return [f"{pad}{name} = {_code(e)}" for name, e in lines]


def _unpack(k, pad):
    return [f"{pad}{', '.join(f'{v}_{k}' for v in _GROUP)} = g{k}",
            f"{pad}N_{k} = index_{k}.size",
            f"{pad}K_{k} = damp_{k}.shape[2]"]


def _phase1(prog, k, pad, lead_computed):
    """Agent j's messages into ``msg[i, :]``."""
    lines = prog.lines(prog.message_sinks)
    used = prog.reads(lines, [prog.nodes[s_] for s_ in prog.message_sinks])
    src = [f"{pad}i = index_{k}[j]"]
    src += _loads(prog, k, used, pad, lead_computed) + _body(lines, pad)
    src += [f"{pad}msg[i, {r}] = {s_}"
            for r, s_ in enumerate(prog.message_sinks)]
    return src


def _phase2(prog, k, pad, lead_computed):
    """Agent j's aggregates ``sum_j a_ij msg_j``, disturbances,
    derivatives into `out` and, with ``want_y``, outputs into ``Y``."""
    done = set()
    l2 = prog.lines(prog.derivative, done)
    l3 = prog.lines(prog.output_sinks, done)
    used2 = prog.reads(l2, [prog.nodes[s_] for s_ in prog.derivative])
    used3 = prog.reads(l3, [prog.nodes[s_] for s_ in prog.output_sinks]) \
        - used2 - {n_ for n_, _ in l2}
    kinds = _inputs(prog, used2 | used3)
    src = [f"{pad}i = index_{k}[j]"]
    nbrs = kinds.get("nbr", [])
    if nbrs:                            # sum_j a_ij msg_j, row by row
        src += [f"{pad}{name} = 0.0" for name, _ in nbrs]
        src += [f"{pad}for kk in range(indptr[i], indptr[i + 1]):",
                f"{pad}    wt = data[kk]",
                f"{pad}    nbr = indices[kk]"]
        src += [f"{pad}    {name} += wt * msg[nbr, {r}]" for name, r in nbrs]
    dists = kinds.get("dist", [])
    if dists:                           # the disturbances: sums of sinusoids
        src += [f"{pad}{name} = doff_{k}[j, {r}]" for name, r in dists]
        src += [f"{pad}for kk in range(K_{k}):"]
        src += [f"{pad}    {name} += damp_{k}[j, {r}, kk] * math.sin("
                f"dfreq_{k}[j, {r}, kk] * t + dphase_{k}[j, {r}, kk])"
                for name, r in dists]
    src += _loads(prog, k, used2, pad, lead_computed) + _body(l2, pad)
    src += [f"{pad}out[off_{k} + j * {prog.nstates} + {r}] = {s_}"
            for r, s_ in enumerate(prog.derivative)]
    tail = _loads(prog, k, used3, pad + "    ", lead_computed) + \
        _body(l3, pad + "    ") + \
        [f"{pad}    Y[pos_{k}[j, {r}]] = {s_}"
         for r, s_ in enumerate(prog.output_sinks)]
    return src + [f"{pad}if want_y:"] + tail


def _leader(programs, pad, y_r=False, skip=()):
    """Lines computing the leader's signals the groups read (``ld_k_l``,
    the sums of sinusoids of `masndo.fast.compiled.runtime.leader`, in its
    order of operations) or, with `y_r`, ``ld_0_l`` (y_r) for l < m;
    names in `skip` are not computed.  Returns the lines and ``{name:
    (row, column)}`` of what they compute."""
    want = {}
    for prog in programs if not y_r else ():
        used = prog.reads(prog.lines(prog.message_sinks + prog.derivative +
                                     prog.output_sinks))
        for name, idx in _inputs(prog, used).get("lead", []):
            want[name] = idx
    for l in range(programs[0].m if y_r and programs else 0):
        want[f"ld_0_{l}"] = (0, l)
    want = {n_: v for n_, v in want.items() if n_ not in skip}
    if not want:
        return [], want
    src = [f"{pad}{name} = 0.0" for name in want]
    src += [f"{pad}for kk in range(lw.shape[1]):"]
    src += [f"{pad}    {name} += lr[{a}, {b}, kk] * math.sin(lw[{b}, kk] * t "
            f"+ lp[{a}, {b}, kk])" for name, (a, b) in want.items()]
    src += [f"{pad}{name} += lo[{b}]" for name, (a, b) in want.items()
            if a == 0]
    return src, want


def kernel_source(prog, k, parallel=False):
    """Group `k`'s two kernels of a parallel module, ``phase1_k`` (every
    agent's messages) and ``phase2_k`` (the rest), over chunks of agents
    on numba's threads (`module_source`)."""
    deco = f"@nb.njit(cache=True, parallel=True, {_IEEE})" if parallel \
        else f"@nb.njit(cache=True, {_IEEE})"
    chunks = ["    nch = min(NCHUNK, N_{k}) if N_{k} > 0 else 1",
              "    for ch in nb.prange(nch):          # agents in chunks",
              "        j0 = ch * N_{k} // nch",
              "        j1 = (ch + 1) * N_{k} // nch",
              "        for j in range(j0, j1):"]
    chunks = [c.format(k=k) for c in chunks]
    src = [deco, f"def phase1_{k}(X, msg, deg, h, lead, g{k}):",
           f'    """Group {k}: every agent\'s messages into msg[i, :]."""']
    src += _unpack(k, "    ") + chunks + _phase1(prog, k, " " * 12, False)
    src += ["", "", deco,
            f"def phase2_{k}(t, X, out, Y, want_y, msg, indptr, indices, "
            f"data, deg, h, lead, g{k}):",
            f'    """Group {k}: the derivatives into out and, if want_y, '
            f'the outputs into Y[pos[j]]."""']
    src += _unpack(k, "    ") + chunks + _phase2(prog, k, " " * 12, False)
    return "\n".join(src) + "\n"


#: the kernels divide as IEEE 754 does (numba's ``error_model="numpy"``):
#: no test and branch per division (python's model raises
#: ZeroDivisionError); a division by zero gives inf or NaN, which the
#: integrator meets as a rejected step (its error norm is NaN) and the
#: watchdog reports as a step size that collapsed, at its time
_IEEE = 'error_model="numpy"'

_EVALUATE_DOC = '''    """dX/dt into out and, if Y is not empty, the agents' outputs into Y
    and the leader's y_r into work[4]; work is workspace's (the arguments
    and the scratch)."""'''


def _serial_evaluate(programs):
    """``evaluate``: every group's agents in one function, the leader's
    signals computed once."""
    G = len(programs)
    groups = ", ".join(f"g{k}" for k in range(G))
    src = [_NO_NRT,
           "def evaluate(t, X, out, Y, work):",
           _EVALUATE_DOC,
           "    args, msg, y_r = work[0], work[1], work[4]",
           "    want_y = Y.size > 0",
           f"    {_COMMON}, {groups}{',' if G == 1 else ''} = args"]
    lead, have = _leader(programs, "    ")
    src += lead
    for k in range(G):
        src += _unpack(k, "    ")
    for k, prog in enumerate(programs):
        src += [f"    for j in range(N_{k}):              # group {k}: "
                f"messages"] + _phase1(prog, k, " " * 8, True)
    for k, prog in enumerate(programs):
        src += [f"    for j in range(N_{k}):              # group {k}: "
                f"derivatives, outputs"] + _phase2(prog, k, " " * 8, True)
    late, _ = _leader(programs, "        ", y_r=True, skip=have)
    src += ["    if want_y:"] + late
    src += [f"        y_r[{l}] = ld_0_{l}"
            for l in range(programs[0].m if programs else 0)]
    return src


def _parallel_evaluate(programs):
    """``evaluate`` calling each group's threaded kernels."""
    G = len(programs)
    groups = ", ".join(f"g{k}" for k in range(G))
    src = [kernel_source(prog, k, parallel=True)
           for k, prog in enumerate(programs)]
    src += ["", f"@nb.njit(cache=True, {_IEEE})",
            "def evaluate(t, X, out, Y, work):",
            _EVALUATE_DOC,
            "    args, msg, y_r = work[0], work[1], work[4]",
            "    want_y = Y.size > 0",
            f"    {_COMMON}, {groups}{',' if G == 1 else ''} = args",
            "    lead = leader(t, lr, lw, lp, lo)"]
    src += [f"    phase1_{k}(X, msg, deg, h, lead, g{k})" for k in range(G)]
    src += [f"    phase2_{k}(t, X, out, Y, want_y, msg, indptr, indices, "
            f"data, deg, h, lead, g{k})" for k in range(G)]
    src += ["    if want_y:",
            "        for l in range(y_r.size):",
            "            y_r[l] = lead[0, l]"]
    return src


def _layout(programs):
    """``to_kernel(X, Z, args)`` and ``to_fused(Z, X, args)``: a state
    vector from the fused layout (`masndo.fast.fused.FusedLoop`: state
    row r of a group's agents contiguous, ``X[off + r N + j]``) into the
    kernels' (agent j's rows contiguous, ``Z[off + j S + r]``, S the
    group's rows), and back (module docstring)."""
    G = len(programs)
    groups = ", ".join(f"g{k}" for k in range(G))
    src = []
    for name, doc, dst, srcx in (
            ("to_kernel", "X (the fused layout) into Z (the kernels')",
             "Z[off_{k} + j * {S} + r]", "X[off_{k} + r * N_{k} + j]"),
            ("to_fused", "Z (the kernels' layout) into X (the fused one)",
             "X[off_{k} + r * N_{k} + j]", "Z[off_{k} + j * {S} + r]")):
        args = "(X, Z, args)" if name == "to_kernel" else "(Z, X, args)"
        src += ["@nb.njit(cache=True, _nrt=False)", f"def {name}{args}:",
                f'    """{doc}."""',
                f"    {_COMMON}, {groups}{',' if G == 1 else ''} = args"]
        for k, prog in enumerate(programs):
            S = prog.nstates
            src += _unpack(k, "    ")
            src += [f"    for j in range(N_{k}):",
                    f"        for r in range({S}):",
                    f"            {dst.format(k=k, S=S)} = "
                    f"{srcx.format(k=k, S=S)}"]
        src += ["", ""]
    return src


def module_source(programs, parallel=False):
    """The module for a loop whose groups have `programs` (`GroupProgram`,
    in order); with `parallel`, the kernels run over chunks of agents on
    numba's threads.

    Its functions (``args`` is `masndo.fast.compiled._pack`'s tuple):

    * ``evaluate(t, X, out, Y, work)``: the derivatives and, if `Y` is
      not empty, the agents' outputs (and y_r into ``work[4]``); in a
      serial module every group's agents in one function, straight-line
      per agent, without numba's reference counting (it allocates
      nothing);
    * ``rhs(t, X, out, args)``, ``outputs(t, X, Y, yr_at, args)``,
      ``outputs_at(ts, XsT, ny, yr_at, args) -> Y (T, ny)`` (XsT (T, n));
    * ``workspace(args, n) -> (args, msg, dx, no_y, y_r)``: one
      integration's scratch (its own message array, so runs on several
      threads share nothing but `args`); every call of ``evaluate`` has
      the same argument types, so numba compiles it once;
    * ``integrate`` (`integrator_source`) and ``integrate_metrics``
      (`metrics_source`);
    * what `_extensions` adds (the ensemble integrator).

    numba compiles a function on its first call only.
    """
    nmsg = programs[0].nmsg if programs else 0
    parts = ['"""Generated by masndo.fast.compiled.codegen: do not edit."""',
             "import math", "", "import numpy as np", "import numba as nb",
             "", "from masndo.fast.compiled.runtime import leader, nanmax",
             INTEGRATOR_IMPORTS, "",
             f"NCHUNK = {PARALLEL_CHUNKS if parallel else 1}",
             f"NMSG = {nmsg}", f"NLEAD = {programs[0].m if programs else 0}",
             "", ""]
    body = _parallel_evaluate(programs) if parallel else \
        _serial_evaluate(programs)
    body += ["", ""] + _layout(programs)
    body += [_WRAPPERS.replace("\nCORE\n", f"\n{_CORE[parallel]}\n"),
             integrator_source("_rhs_w", parallel), "",
             metrics_source(parallel)]
    body += ["", ""] + _extensions()
    return "\n".join(parts + body) + "\n"


#: a function that allocates nothing: no reference counting (numba's
#: increments and decrements of every array unpacked from the arguments
#: would cost more than the arithmetic)
_NO_NRT = f"@nb.njit(cache=True, _nrt=False, {_IEEE})"

_WRAPPERS = '''

@nb.njit(cache=True)
def workspace(args, n):
    """One integration's scratch: (args, messages, derivatives, an empty
    Y (no outputs), y_r)."""
    return (args, np.empty((args[4].size, NMSG)), np.empty(n), np.empty(0),
            np.empty(NLEAD))


@nb.njit(inline="always")
def _rhs_w(t, X, out, work):
    evaluate(t, X, out, work[3], work)


@nb.njit(inline="always")
def _outputs_w(t, X, Y, ny, work):
    evaluate(t, X, work[2], Y, work)


@nb.njit(cache=True, _nrt=False)
def _with_y_r(Y, yr_at, work):
    for l in range(min(Y.size - yr_at, work[4].size)):
        Y[yr_at + l] = work[4][l]


@nb.njit(cache=True)
def rhs(t, X, out, args):
    """dX/dt into out, both in the fused layout."""
    work = workspace(args, X.size)
    Z = np.empty(X.size)
    to_kernel(X, Z, args)
    evaluate(t, Z, work[2], work[3], work)
    to_fused(work[2], out, args)


@nb.njit(cache=True)
def outputs(t, X, Y, yr_at, args):
    """The outputs into Y at (t, X), X in the fused layout."""
    work = workspace(args, X.size)
    Z = np.empty(X.size)
    to_kernel(X, Z, args)
    evaluate(t, Z, work[2], Y, work)
    _with_y_r(Y, yr_at, work)


CORE
def _outputs_core(ts, XsT, Y, yr_at, Z, work):
    for k in range(ts.size):
        to_kernel(XsT[k], Z, work[0])
        evaluate(ts[k], Z, work[2], Y[k], work)
        _with_y_r(Y[k], yr_at, work)


@nb.njit(cache=True)
def outputs_at(ts, XsT, ny, yr_at, args):
    """The outputs (T, ny) at the times ts of the states XsT (T, n, the
    fused layout): one time's states and outputs contiguous."""
    Y = np.empty((ts.size, ny))
    n = XsT.shape[1]
    _outputs_core(ts, XsT, Y, yr_at, np.empty(n), workspace(args, n))
    return Y

'''


def _specialise(template, name, deco="@nb.njit(cache=True)", **bound):
    """The text of a template function (`dopri.dopri5`,
    `runtime.accumulate`) compiled as `name` (decorator `deco`): its
    leading parameters `bound` (``param=function name``) removed and
    their calls bound to the named functions."""
    src = inspect.getsource(template)
    head = f"def {template.__name__}({', '.join(bound)}, "
    assert src.startswith(head), (template, bound)
    src = f"def {name}(" + src[len(head):]
    for param, target in bound.items():
        assert f" {param}(" in src, (template, param)
        src = src.replace(f" {param}(", f" {target}(")
    return f"{deco}\n" + src


#: the templates compiled into their callers only (numba inlines them), so
#: each entry point is one compilation unit
_INLINE = '@nb.njit(inline="always")'


#: the integrator's core (`dopri.dopri5`) and the outputs' loop, which
#: allocate nothing: in a serial module compiled without numba's reference
#: counting (their callees too, and the serial ``evaluate`` allocates
#: nothing either); a threaded module's ``evaluate`` calls numba's threads
#: and the leader's sums (`runtime.leader`), which need it
_CORE = {False: "@nb.njit(cache=True, _nrt=False)",
         True: "@nb.njit(cache=True)"}

_INTEGRATE = '''

@nb.njit(cache=True)
def integrate(args, y0, t_eval, t_end, rtol, atol, max_state, window,
              min_span, ulps):
    """`_integrate_core` (`dopri.dopri5`) from y0 with a run's scratch:
    (status, t_stop, Y, nfev, nsteps, value), Y (n, T) the transpose of
    the (T, n) array the states are stored in (y0 and Y in the fused
    layout; the steps run in the kernels', `to_kernel`)."""
    sink = np.full((t_eval.size, y0.size), np.nan)
    x_end = np.empty(y0.size)
    K, y, ynew, tmp, Q, ring = scratch(y0.size, window)
    to_kernel(y0, y, args)
    status, t_stop, nfev, nsteps, value = _integrate_core(
        args, t_eval, t_end, rtol, atol, max_state, window, min_span, ulps,
        sink, x_end, workspace(args, y0.size), K, y, ynew, tmp, Q, ring)
    return status, t_stop, sink.T, nfev, nsteps, value


@nb.njit(cache=True, _nrt=False)
def _store(Y, k, t, y, work):
    """`dopri.dopri5`'s ``emit`` of ``integrate``: the state into ``Y[k]``
    in the fused layout (`to_fused`; Y (T, n): one output time's states
    contiguous)."""
    to_fused(y, Y[k], work[0])
'''

_INTEGRATE_METRICS = '''

@nb.njit(cache=True)
def integrate_metrics(args, y0, t_eval, t_end, rtol, atol, max_state,
                      window, min_span, ulps, t_after, band, ny, k0, rows,
                      acc, x_end):
    """`_metrics_core` (`dopri.dopri5`) from y0 with a run's scratch:
    (status, t_stop, nfev, nsteps, value); y0 and x_end in the fused
    layout."""
    sink = (np.empty(ny), ny, t_after, band, k0, rows, acc)
    K, y, ynew, tmp, Q, ring = scratch(y0.size, window)
    to_kernel(y0, y, args)
    z_end = np.empty(y0.size)
    res = _metrics_core(
        args, t_eval, t_end, rtol, atol, max_state, window, min_span, ulps,
        sink, z_end, workspace(args, y0.size), K, y, ynew, tmp, Q, ring)
    to_fused(z_end, x_end, args)
    return res
'''


#: what `integrator_source` asks of a module besides its ``rhs``, for a
#: module of one layout whose arguments are its workspace (``rhs(t, X,
#: out, args)`` allocating its own scratch): ``workspace``, ``to_kernel``
#: and ``to_fused`` that convert nothing
ONE_LAYOUT = '''
@nb.njit(cache=True)
def workspace(args, n):
    return args


@nb.njit(cache=True)
def to_kernel(X, Z, args):
    for i in range(X.size):
        Z[i] = X[i]


@nb.njit(cache=True)
def to_fused(Z, X, args):
    for i in range(Z.size):
        X[i] = Z[i]
'''


#: the step's vector work (`dopri.dopri5`'s ``stage``, ``scaled_error``,
#: ``interpolant``) in a serial and in a threaded module
_VECTOR = {False: dict(stage="_stage", scaled_error="_scaled_error",
                       interpolant="_interpolant"),
           True: dict(stage="_stage_wide", scaled_error="_error_wide",
                      interpolant="_interpolant_wide")}


def integrator_source(rhs="rhs", parallel=False):
    """`dopri.dopri5` compiled as ``_integrate_core`` and its entry point
    ``integrate(args, y0, t_eval, t_end, rtol, atol, max_state, window,
    min_span, ulps) -> (status, t_stop, Y, nfev, nsteps, value)`` (the
    last three arguments are the watchdog's,
    `masndo.loop.simulate.watchdog_limits`; `Y` (n, len(t_eval)) the
    states at the output times, NaN past t_stop), evaluating ``rhs(t, X,
    out, work)`` with ``work = workspace(args, n)`` and converting the
    states with ``to_kernel`` and ``to_fused`` (functions of the module:
    `_layout`'s, or `ONE_LAYOUT`'s for a module of one layout).  The entry point allocates the run's scratch
    (`dopri.scratch`, the workspace) and the core runs the steps without
    reference counting; with `parallel`, its vector work runs on numba's
    threads for large states (`dopri.THREADED_FROM`)."""
    from masndo.fast.compiled import dopri
    return _specialise(dopri.dopri5, "_integrate_core", _CORE[parallel],
                       rhs=rhs, emit="_store", **_VECTOR[parallel]) + \
        _INTEGRATE


def metrics_source(parallel=False):
    """``integrate_metrics``: the module's `integrate` (`dopri.dopri5`, the
    same steps and states) reducing the outputs at the output times to
    the metrics' accumulators (`runtime.accumulate`) instead of storing
    the states::

        integrate_metrics(args, y0, t_eval, t_end, rtol, atol, max_state,
                          window, min_span, ulps, t_after, band, ny, k0,
                          rows, acc, x_end) -> (status, t_stop, nfev,
                                                nsteps, value)

    `rows` and `acc` are `runtime.accumulate`'s tuples (`acc` updated in
    place, so segments of one run chain), `ny` the number of agents'
    outputs (the leader's y_r position), `k0` the index of ``t_eval[0]``
    in the run's output times, `x_end` (n,) receives the state at
    t_stop.  It allocates only its own scratch, so another compiled
    function of the module may call it from numba threads (one run
    each)."""
    from masndo.fast.compiled import dopri, runtime
    return "\n".join([
        _specialise(runtime.accumulate, "_accumulate", _INLINE,
                    outputs="_outputs_w"), "",
        _specialise(dopri.dopri5, "_metrics_core", _CORE[parallel],
                    rhs="_rhs_w", emit="_accumulate", **_VECTOR[parallel]) +
        _INTEGRATE_METRICS])


def _extensions():
    """Text other modules of `masndo.fast.compiled` add to every generated
    module: the ensemble integrator (`ensemble.ensemble_source`), when
    present."""
    try:
        from masndo.fast.compiled import ensemble
    except ImportError:
        return []
    source = getattr(ensemble, "ensemble_source", None)
    return [] if source is None else [source()]


INTEGRATOR_IMPORTS = ("from masndo.fast.compiled.dopri import _A, _B, _C, _E, "
                      "_P, _copy, _dense, _error_wide, _interpolant, "
                      "_interpolant_wide, _maxabs, _rms, _scaled_error, "
                      "_stage, _stage_wide, scratch")

#: the files whose text a generated module holds or imports (its cache key)
_SOURCES = ("runtime.py", "dopri.py", "codegen.py", "program.py",
            "ensemble.py")


def cache_dir():
    """Where generated modules go: ``$MASNDO_CACHE_DIR``, else
    ``$XDG_CACHE_HOME/masndo`` (``~/.cache/masndo``).  If that cannot be
    written, a private temporary folder (mode 700, owned by this user:
    the modules in it are imported, so nobody else may write there)."""
    env = os.environ.get("MASNDO_CACHE_DIR")
    if env:
        base = Path(env)
    else:
        xdg = os.environ.get("XDG_CACHE_HOME")
        base = (Path(xdg) if xdg else Path.home() / ".cache") / "masndo"
    try:
        base.mkdir(parents=True, exist_ok=True)
        check_writable(base)
        return base
    except OSError:                 # OutputNotWritableError is an OSError
        pass
    fallback = Path(tempfile.gettempdir()) / f"masndo-{os.getuid()}"
    try:
        fallback.mkdir(mode=0o700, exist_ok=True)
        st = fallback.stat()
        if st.st_uid == os.getuid() and not st.st_mode & 0o077 and \
                fallback.is_dir() and not fallback.is_symlink():
            return fallback
    except OSError:
        pass
    return Path(tempfile.mkdtemp(prefix="masndo-"))


def load_module(source):
    """Import `source` from the cache folder, written there first under its
    hash if needed.  A file of that name whose text is not `source`
    (truncated, edited) is replaced; a file another process is writing at
    the same time is never replaced once complete, so numba's cache index
    (stamped with the file's time) stays valid for every process."""
    import numba
    key = hashlib.sha256()
    key.update(source.encode())
    for f in _SOURCES:
        if (_HERE / f).exists():
            key.update((_HERE / f).read_bytes())
    key.update(numba.__version__.encode())
    name = f"masndo_kernel_{key.hexdigest()[:20]}"
    if name in sys.modules:
        return sys.modules[name]
    folder = cache_dir()
    path = folder / f"{name}.py"
    if not _holds(path, source):
        # wrong text (truncated, edited): replace it; none yet: the first
        # complete writer wins
        with atomic_file(path, keep_existing=not path.exists()) as fh:
            fh.write(source)
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    try:
        spec.loader.exec_module(module)
    except BaseException:
        del sys.modules[name]
        raise
    return module


def _holds(path, source):
    try:
        return path.read_text() == source
    except (OSError, UnicodeDecodeError):
        return False
