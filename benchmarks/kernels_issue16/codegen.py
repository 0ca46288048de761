"""Generated code: the fused loop's kernels, printed from the protocol's
definition, and the module that joins the groups of a loop.

`module_source` prints, for a loop's groups (one
`masndo.fast.compiled.program.GroupProgram` each, in `FusedLoop.groups`
order), two numba kernels per group: ``phase1_k`` (every agent's
messages, `Protocol.messages`) and ``phase2_k`` (the neighbours'
aggregates ``sum_j a_ij msg_j`` from the CSR adjacency, the disturbances,
then the agent's straight-line code: controller, plant, derivatives and,
when asked, outputs), and ``evaluate(t, X, out, Y, args)``, ``rhs(t, X,
out, args)``, ``outputs(t, X, Y, yr_at, args)``, ``outputs_at`` and the
compiled integrator (`integrator_source`).  Only the loops over agents,
over a row's neighbours and over the disturbance terms are written here,
as a template; n, m and s are known when the module is printed, so
everything per agent is straight-line code.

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

__all__ = ["module_source", "load_module", "cache_dir", "kernel_source"]

_HERE = Path(__file__).parent


def _code(expr):
    """A float expression in Python (``math`` functions), numba-ready."""
    return pycode(sp.sympify(expr).evalf(17) if expr.is_number else expr,
                  fully_qualified_modules=True)


#: chunks of agents in a parallel module (several per thread, to balance)
PARALLEL_CHUNKS = 64


def _loads(prog, used, indent):
    """Lines loading the input symbols `used` of one agent ``j`` (global
    index ``i``) of a group (`GroupProgram.decode_inputs`)."""
    pad = " " * indent
    src = {"state": "X[off + {} * N + j]", "param": "P[j, {}]",
           "nbr": "agg[{}]", "lead": "lead[{}, {}]", "deg": "deg[i]",
           "h": "h[i]", "dist": "dist[{}]"}
    out = []
    for name, kind, idx in prog.decode_inputs(used):
        args = idx if isinstance(idx, tuple) else (idx,)
        out.append(f"{pad}{name} = {src[kind].format(*args)}")
    return out


def _body(lines, indent):
    pad = " " * indent
    return [f"{pad}{name} = {_code(e)}" for name, e in lines]


def kernel_source(prog, k, parallel=False):
    """The two numba kernels of group `k` (`module_source`)."""
    deco = "@nb.njit(cache=True, parallel=True)" if parallel else \
        "@nb.njit(cache=True)"
    nm = prog.nplant
    # phase 1: messages
    l1 = prog.lines(prog.message_sinks)
    used1 = prog.reads(l1, [prog.nodes[s_] for s_ in prog.message_sinks])
    src = [deco,
           f"def phase1_{k}(X, msg, deg, h, lead, g):",
           f'    """Group {k}: every agent\'s messages into msg[:, i]."""',
           "    index, off, P = g[0], g[1], g[2]",
           "    N = index.size",
           "    nch = min(NCHUNK, N) if N > 0 else 1",
           "    for ch in nb.prange(nch):          # agents in chunks",
           "        j0 = ch * N // nch",
           "        j1 = (ch + 1) * N // nch",
           "        for j in range(j0, j1):",
           "            i = index[j]"]
    src += _loads(prog, used1, 12) + _body(l1, 12)
    for r, s_ in enumerate(prog.message_sinks):
        src.append(f"            msg[{r}, i] = {_code(prog.nodes[s_])}")
    src += ["", ""]
    # phase 2: aggregates, straight-line code, derivatives, outputs
    done = set()
    l2 = prog.lines(prog.derivative, done)
    l3 = prog.lines(prog.output_sinks, done)
    used2 = prog.reads(l2, [prog.nodes[s_] for s_ in prog.derivative])
    used3 = prog.reads(l3, [prog.nodes[s_] for s_ in prog.output_sinks]) \
        - used2 - {n_ for n_, _ in l2}
    src += [deco,
            f"def phase2_{k}(t, X, out, Y, msg, indptr, indices, data, deg, "
            f"h, lead, g):",
            f'    """Group {k}: the derivatives into out and, if Y is not '
            f'empty, the outputs into Y[pos[j]]."""',
            "    index, off, P, damp, dfreq, dphase, doff, pos = (",
            "        g[0], g[1], g[2], g[3], g[4], g[5], g[6], g[7])",
            "    N = index.size",
            "    K = damp.shape[2]",
            "    R = msg.shape[0]",
            "    want_y = Y.size > 0",
            "    nch = min(NCHUNK, N) if N > 0 else 1",
            "    for ch in nb.prange(nch):          # agents in chunks",
            "        j0 = ch * N // nch",
            "        j1 = (ch + 1) * N // nch",
            "        agg = np.empty(max(R, 1))",
            f"        dist = np.empty({max(nm, 1)})",
            "        for j in range(j0, j1):",
            "            i = index[j]",
            "            # sum_j a_ij msg_j over the row's neighbours",
            "            for r in range(R):",
            "                agg[r] = 0.0",
            "            for kk in range(indptr[i], indptr[i + 1]):",
            "                wt = data[kk]",
            "                nbr = indices[kk]",
            "                for r in range(R):",
            "                    agg[r] += wt * msg[r, nbr]",
            "            # the disturbances: sums of sinusoids",
            f"            for r in range({nm}):",
            "                acc = doff[j, r]",
            "                for kk in range(K):",
            "                    acc += damp[j, r, kk] * np.sin(",
            "                        dfreq[j, r, kk] * t + dphase[j, r, kk])",
            "                dist[r] = acc"]
    src += _loads(prog, used2, 12) + _body(l2, 12)
    for r, s_ in enumerate(prog.derivative):
        src.append(f"            out[off + {r} * N + j] = "
                   f"{_code(prog.nodes[s_])}")
    src += ["            if not want_y:", "                continue"]
    src += _loads(prog, used3, 12) + _body(l3, 12)
    for r, s_ in enumerate(prog.output_sinks):
        src.append(f"            Y[pos[j, {r}]] = {_code(prog.nodes[s_])}")
    return "\n".join(src) + "\n"


def module_source(programs, parallel=False):
    """The module for a loop whose groups have `programs` (`GroupProgram`,
    in order); with `parallel`, the kernels run over chunks of agents on
    numba's threads."""
    parts = ['"""Generated by masndo.fast.compiled.codegen: do not edit."""',
             "import math", "", "import numpy as np", "import numba as nb",
             "", "from kernels_issue16.runtime import leader",
             INTEGRATOR_IMPORTS, "",
             f"NCHUNK = {PARALLEL_CHUNKS if parallel else 1}", "", ""]
    for k, prog in enumerate(programs):
        parts += [kernel_source(prog, k, parallel=parallel), ""]
    G = len(programs)
    groups = ", ".join(f"g{k}" for k in range(G))
    body = ["@nb.njit(cache=True)",
            "def evaluate(t, X, out, Y, args):",
            f"    msg, indptr, indices, data, deg, h, lr, lw, lp, lo, "
            f"{groups}{',' if G == 1 else ''} = args",
            "    lead = leader(t, lr, lw, lp, lo)"]
    body += [f"    phase1_{k}(X, msg, deg, h, lead, g{k})" for k in range(G)]
    body += [f"    phase2_{k}(t, X, out, Y, msg, indptr, indices, data, deg, "
             f"h, lead, g{k})" for k in range(G)]
    body += ["    return lead", "", "",
             "@nb.njit(cache=True)",
             "def rhs(t, X, out, args):",
             "    evaluate(t, X, out, np.empty(0), args)", "", "",
             "@nb.njit(cache=True)",
             "def outputs(t, X, Y, yr_at, args):",
             "    lead = evaluate(t, X, np.empty(X.size), Y, args)",
             "    for l in range(Y.size - yr_at):      # y_r (not v0)",
             "        Y[yr_at + l] = lead[0, l]", "", "",
             "@nb.njit(cache=True)",
             "def outputs_at(ts, Xs, ny, yr_at, args):",
             "    Y = np.empty((ny, ts.size))",
             "    y = np.empty(ny)",
             "    for k in range(ts.size):",
             "        outputs(ts[k], Xs[:, k].copy(), y, yr_at, args)",
             "        Y[:, k] = y",
             "    return Y", "", "", integrator_source()]
    return "\n".join(parts + body) + "\n"


def _specialise(template, k, param="level", name=None, parallel=False):
    """The text of a template (`dopri.dopri5`) with its first
    parameter `param` bound to the function ``{param}_{k}``, compiled as
    `name` (``<template>_{k}``), with numba threads if `parallel`."""
    src = inspect.getsource(template)
    head = f"def {template.__name__}({param}, "
    assert src.startswith(head) and src.count(f"{param}(") >= 1
    name = name or f"{template.__name__}_{k}"
    src = src.replace(head, f"def {name}(", 1)
    bound = f"{param}_{k}" if k is not None else param
    deco = "@nb.njit(cache=True, parallel=True)\n" if parallel else \
        "@nb.njit(cache=True)\n"
    return deco + src.replace(f" {param}(", f" {bound}(")


def integrator_source(rhs="rhs"):
    """`dopri.dopri5` compiled as ``integrate(args, y0, t_eval, t_end,
    rtol, atol, max_state, window, min_span, ulps)`` for the module's
    function `rhs` (the last three are the watchdog's,
    `masndo.loop.simulate.watchdog_limits`)."""
    from kernels_issue16 import dopri
    src = _specialise(dopri.dopri5, None, param="rhs", name="integrate")
    return src.replace(" rhs(", f" {rhs}(")


INTEGRATOR_IMPORTS = ("from kernels_issue16.dopri import _A, _B, _C, _E, "
                      "_P, _dense, _maxabs, _rms")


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
    for f in ("runtime.py", "dopri.py", "codegen.py"):
        key.update((_HERE / f).read_bytes())
    key.update(numba.__version__.encode())
    name = f"masndo_kernel16_{key.hexdigest()[:20]}"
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
