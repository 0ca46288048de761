"""How many threads a computation gets: from its size and the cores free.

The compiled kernels (numba's threads), the BLAS behind numpy's dense
linear algebra (OpenBLAS, MKL: their own threads) and the worker
processes of a sweep all share the same cores.  On a busy machine a
threaded kernel whose threads wait on a core another process holds runs
slower than the same kernel on one thread, so masndo decides:

- `kernel_threads(work, serial_below)`: one thread below a size measured
  on the machine (each caller's ``serial_below``, e.g.
  `masndo.fast.compiled.PARALLEL_FROM_AGENTS`), above it the cores free
  now (`free_cores`), never more than the cores this process may run on
  (its affinity and CPU quota), nor more than a limit in force
  (`limited`, ``NUMBA_NUM_THREADS``);
- `numba_threads(n)`: numba's threads for one call (``with
  numba_threads(k): module.integrate(...)``; a parallel kernel launched
  with one thread runs in the calling thread);
- `blas_threads(n=1)`: the BLAS threads around small dense linear algebra
  (threadpoolctl; without it, nothing is limited);
- `worker_environment()` and `limited(1)`: one thread for each worker of
  a sweep (`masndo.studies.parallel.Cluster` puts both in place).

The cores free are measured once per run (a call of `kernel_threads`
before an integration), never per evaluation of a right-hand side: the
measure is a sample of ``/proc/stat`` over `SAMPLE_S` seconds, kept for
`KEEP_S` seconds, and runs below ``serial_below`` never measure.  A run
keeps the threads it started with even if the load changes meanwhile.
"""

import contextlib
import os
import threading
import time
from collections.abc import Iterator
from typing import Any

__all__ = ["free_cores", "usable_cores", "kernel_threads", "max_threads",
           "numba_threads", "blas_threads", "worker_environment", "limited",
           "SAMPLE_S", "KEEP_S", "BUSY_FROM", "THREAD_VARIABLES"]

#: seconds over which `free_cores` samples the machine's load
SAMPLE_S = 0.1

#: seconds for which a measure of `free_cores` is reused
KEEP_S = 1.0

#: a core counts as busy when other processes use this fraction of it
#: (summed over the cores this process may run on)
BUSY_FROM = 0.5

#: the environment variables that set the threads of numba, OpenMP and
#: the BLAS and vector libraries numpy and scipy may load
THREAD_VARIABLES = ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS",
                    "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
                    "VECLIB_MAXIMUM_THREADS", "NUMEXPR_NUM_THREADS",
                    "BLIS_NUM_THREADS")

_measured: dict[str, Any] = {"at": -float("inf"), "free": None}
_measure_lock = threading.Lock()
_local = threading.local()
_blas: dict[str, Any] = {"key": None, "controller": None}


def usable_cores() -> int:
    """The cores this process may run on: its CPU affinity, at most its
    cgroup's CPU quota (rounded up); >= 1."""
    try:
        n = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):               # not Linux
        n = os.cpu_count() or 1
    quota = _cgroup_quota()
    if quota is not None:
        n = min(n, quota)
    return max(1, n)


def free_cores() -> int:
    """The cores usable by this process now: `usable_cores` minus the
    cores other processes keep busy.

    The load is measured from ``/proc/stat`` over `SAMPLE_S` seconds
    (this process's own CPU time over the interval is not counted as
    load) and the answer kept for `KEEP_S` seconds.  Where ``/proc/stat``
    cannot be read, `usable_cores`.  >= 1.

    Because this process's CPU time is taken out of the load, cores kept
    busy by this process's other threads (a kernel running on another
    thread, a BLAS pool) count as free: two kernels started at once from
    threads of one process may each get every core.  Limit them with
    `limited` or `numba_threads`.
    """
    now = time.monotonic()
    with _measure_lock:
        if now - _measured["at"] < KEEP_S and _measured["free"] is not None:
            return _measured["free"]
        free = _measure(usable_cores())
        _measured.update(at=time.monotonic(), free=free)
        return free


def kernel_threads(work: int, serial_below: int) -> int:
    """The threads for a run of size `work` (agents, runs, ...).

    Parameters
    ----------
    work : int
        The run's size, in the unit of `serial_below`.
    serial_below : int
        Below this size one thread: a threaded kernel costs more in
        launches than it saves (measured by the caller on this machine,
        benchmarks/bench_threads.py).

    Returns
    -------
    int
        1 below `serial_below`; else the cores free now (`free_cores`),
        at most a limit in force (`limited`, the ``NUMBA_NUM_THREADS``
        of the environment).  >= 1.
    """
    cap = _limit()
    if work < serial_below or cap <= 1:
        return 1
    return max(1, min(free_cores(), cap))


def max_threads(work: int, serial_below: int) -> int:
    """The most threads `kernel_threads` can answer for `work` (1 below
    `serial_below`, else the limit in force), without measuring the load:
    whether code for threads is worth building."""
    return 1 if work < serial_below else _limit()


@contextlib.contextmanager
def numba_threads(n: int) -> Iterator[None]:
    """numba's threads set to `n` (at most numba's pool, at least 1) in
    this thread for the block, then put back.

    Use it around one call of a parallel kernel: a parallel kernel
    launched with one thread runs in the calling thread.
    """
    import numba
    old = numba.get_num_threads()
    # (numba.config sets its settings at import, unseen by type checkers)
    pool = numba.config.NUMBA_NUM_THREADS  # type: ignore[attr-defined]
    n = max(1, min(int(n), pool))
    if n == old:                        # as set: nothing to put back
        yield
        return
    numba.set_num_threads(n)
    try:
        yield
    finally:
        numba.set_num_threads(old)


@contextlib.contextmanager
def blas_threads(n: int = 1) -> Iterator[None]:
    """The BLAS libraries numpy and scipy loaded limited to `n` threads
    for the block (threadpoolctl's ``threadpool_limits``); without
    threadpoolctl, nothing is limited.

    Wrap small dense linear algebra (matrices of some tens of states,
    called many times) in it: there a BLAS thread launch costs more than
    the product, and on a busy machine far more.  Also a decorator
    (``@blas_threads(1)``).  The libraries are looked up again only when
    modules were imported since the last call.
    """
    controller = _blas_controller()
    if controller is None:                  # an optional speed-up only
        yield
        return
    with controller.limit(limits=int(n), user_api="blas"):
        yield


def worker_environment() -> dict[str, str]:
    """The environment of a worker process that must use one thread:
    ``{variable: "1"}`` for numba, OpenMP and the BLAS libraries
    (`THREAD_VARIABLES`), to be set before the worker starts."""
    return {k: "1" for k in THREAD_VARIABLES}


@contextlib.contextmanager
def limited(n: int) -> Iterator[None]:
    """At most `n` threads for `kernel_threads` in this thread for the
    block (a sweep's job on a worker of one thread); nested limits keep
    the smallest."""
    old = getattr(_local, "limit", None)
    _local.limit = int(n) if old is None else min(old, int(n))
    try:
        yield
    finally:
        _local.limit = old


# -- helpers ------------------------------------------------------------------

def _limit():
    """The most threads `kernel_threads` may answer: `usable_cores`, a
    `limited` block's limit, ``NUMBA_NUM_THREADS`` if set."""
    cap = usable_cores()
    local = getattr(_local, "limit", None)
    if local is not None:
        cap = min(cap, local)
    env = os.environ.get("NUMBA_NUM_THREADS", "").strip()
    if env.isdigit() and int(env) >= 1:
        cap = min(cap, int(env))
    return max(1, cap)


def _blas_controller():
    """threadpoolctl's controller of the libraries loaded (None without
    threadpoolctl), rebuilt when modules were imported since the last
    (a module may have loaded a BLAS)."""
    import sys
    key = len(sys.modules)
    if _blas["key"] != key:
        try:
            from threadpoolctl import ThreadpoolController
        except ImportError:
            _blas.update(key=key, controller=None)
        else:
            _blas.update(key=len(sys.modules),
                         controller=ThreadpoolController())
    return _blas["controller"]


def _measure(usable, interval=None):
    """`usable` minus the cores busy with other processes over `interval`
    seconds (`SAMPLE_S`); `usable` if ``/proc/stat`` is unreadable.  The
    busy threads of this process count as free (`free_cores`)."""
    interval = SAMPLE_S if interval is None else interval
    try:
        cpus = os.sched_getaffinity(0)
    except (AttributeError, OSError):
        cpus = None
    first, own0, t0 = _busy_jiffies(cpus), _own_cpu_s(), time.monotonic()
    if first is None:
        return usable
    time.sleep(interval)
    second, own1, t1 = _busy_jiffies(cpus), _own_cpu_s(), time.monotonic()
    if second is None:
        return usable
    hz = _clock_ticks()
    busy = (second[0] - first[0]) / hz          # CPU seconds, every process
    span = max(t1 - t0, 1e-3)
    others = max(0.0, busy - (own1 - own0)) / span   # cores in use
    taken = int(others + (1.0 - BUSY_FROM))          # >= BUSY_FROM: a core
    return max(1, usable - taken)


def _busy_jiffies(cpus, path="/proc/stat"):
    """``(busy jiffies, total jiffies)`` summed over the cores `cpus`
    (all if None), from ``/proc/stat``; None if unreadable."""
    try:
        with open(path) as f:
            lines = f.read().splitlines()
    except OSError:
        return None
    busy = total = 0
    for ln in lines:
        if not ln.startswith("cpu") or ln.startswith("cpu "):
            continue
        name, *fields = ln.split()
        if cpus is not None and int(name[3:]) not in cpus:
            continue
        # user nice system idle iowait irq softirq steal (guest is in user)
        vals = [int(v) for v in fields[:8]]
        total += sum(vals)
        busy += sum(vals) - vals[3] - vals[4]
    return (busy, total) if total else None


def _own_cpu_s():
    """This process's CPU seconds (every thread, user and system)."""
    t = os.times()
    return t.user + t.system


def _clock_ticks():
    try:
        return os.sysconf("SC_CLK_TCK")
    except (AttributeError, ValueError, OSError):
        return 100


def _cgroup_quota():
    """The cores of this process's cgroup CPU quota, rounded up (v2
    ``cpu.max``, v1 ``cpu.cfs_quota_us``); None without a quota."""
    for path, parse in (("/sys/fs/cgroup/cpu.max", _quota_v2),
                        ("/sys/fs/cgroup/cpu/cpu.cfs_quota_us", _quota_v1)):
        try:
            with open(path) as f:
                cores = parse(f.read(), path)
        except (OSError, ValueError):
            continue
        if cores is not None:
            return cores
    return None


def _quota_v2(text, path):
    parts = text.split()
    if not parts or parts[0] == "max":
        return None
    period = int(parts[1]) if len(parts) > 1 else 100000
    return max(1, -(-int(parts[0]) // period))


def _quota_v1(text, path):
    quota = int(text)
    if quota <= 0:
        return None
    with open(os.path.join(os.path.dirname(path), "cpu.cfs_period_us")) as f:
        period = int(f.read())
    return max(1, -(-quota // period))
