"""Independent jobs in parallel: the one runner of masndo's studies.

`Cluster` runs picklable jobs (a module-level function and its arguments)
on dask.distributed and hands back each job's outcome as it finishes.  The
cluster is an embedded `LocalCluster` of ``workers`` worker processes (one
thread each) unless ``scheduler`` names an existing one; a scheduler that
does not answer within ``connect_timeout`` seconds, that has no worker, or
whose workers do not have this masndo, is refused before anything runs.
`masndo sweep`, `masndo reproduce` and `masndo sample-study` all run their
work through it::

    jobs = [Job("h = 0.01", run_one, (0.01,)), Job("h = 0.02", run_one,
                                                    (0.02,))]
    with Cluster(workers=2) as cluster:
        for done in cluster.run(jobs, limit=cluster.threads):
            print(done.name, done.result())      # re-raises a job's error
            print(cluster.running())             # the jobs still running

Each job runs on one thread of its own: the embedded cluster's workers
start with numba, OpenMP and the BLAS on one thread each
(`masndo.fast.threads.worker_environment`), and on any cluster a job runs
inside `masndo.fast.threads.limited` (1) and `blas_threads` (1), so that a
compiled kernel in a job stays serial and the workers do not add threads
on top of each other (`one_thread`).

The embedded cluster runs with `QUIET` worker settings, so that the event
loops of its workers and nannies leave the cores to the jobs, and its
workers ignore SIGINT: a Ctrl-C reaches the client alone, which closes the
cluster with every Dask logger silenced and lets `KeyboardInterrupt` go
on (the caller says what was kept).  Dask's nannies write their workers'
variables into this process's environment; it is put back on closing.
"""

import logging
import os
import signal
import threading
from collections import namedtuple

from masndo.errors import ClusterError, SettingsError
from masndo.fast import threads as _threads

__all__ = ["Cluster", "Job", "Finished", "QUIET", "CHECKED",
           "check_workers", "check_scheduler", "one_thread"]

#: A job: ``name`` (for progress and messages), ``fn`` (a module-level
#: function, so that it pickles by reference), ``args`` and an optional
#: Dask ``key`` (the same key means the same task to a shared scheduler).
Job = namedtuple("Job", "name fn args key", defaults=((), None))


class Finished(namedtuple("Finished", "name value error")):
    """A finished job: its ``name``, its return ``value`` and, if it
    failed or was lost (its worker died, the scheduler went away), the
    exception as ``error``."""

    __slots__ = ()

    def result(self):
        """The job's return value; its exception if it failed."""
        if self.error is not None:
            raise self.error
        return self.value


#: Dask settings of the embedded cluster.  A study's jobs are long and
#: CPU-bound, and on a small machine every wake-up of the workers' and
#: nannies' event loops takes a core (and a worker's GIL) from the runs:
#: the statistical profiler (a stack sample of every thread each 10 ms),
#: the event-loop health tick (20 ms), the memory monitor (100 ms) and the
#: system monitor (500 ms).  benchmarks/bench_sweep.py measures what an
#: idle cluster takes with these and with Dask's defaults.  The nannies do
#: not set MALLOC_TRIM_THRESHOLD_ (Dask's 65536, for workers that hold
#: data): set, glibc maps and unmaps every allocation above 128 KB, and
#: warm workers take many more page faults and kernel time
#: (benchmarks/bench_sweep.py prints both).  A value the user exported is
#: still inherited.  Each worker loads this module as a preload, which
#: makes it ignore SIGINT (`dask_setup`).  The workers start with one
#: thread for numba, OpenMP and the BLAS libraries
#: (`masndo.fast.threads.worker_environment`; Dask sets OpenMP's and two
#: BLAS's only).  A cluster given by ``scheduler`` keeps its own settings.
QUIET = {"distributed.worker.profile.enabled": False,
         "distributed.admin.tick.interval": "1s",
         "distributed.worker.memory.monitor-interval": "1s",
         "distributed.admin.system-monitor.interval": "5s",
         "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None,
         **{f"distributed.nanny.pre-spawn-environ.{k}": v
            for k, v in _threads.worker_environment().items()},
         "distributed.worker.preload": [__name__]}

#: the packages whose versions decide a run's numbers
CHECKED = ("masndo", "numpy", "scipy", "control", "numba")


def dask_setup(worker):
    """Dask preload of the embedded cluster's workers: ignore SIGINT, so
    that a Ctrl-C in the terminal interrupts the client only (which then
    closes the cluster) and no worker prints a KeyboardInterrupt."""
    _ignore_sigint()


def one_thread(fn, *args):
    """``fn(*args)`` on one thread: `masndo.fast.threads.limited` (1) (a
    compiled kernel chooses serial code) and `blas_threads` (1).  Every
    job of `Cluster.run` runs through it."""
    import importlib
    importlib.import_module("numpy")        # its BLAS loaded: limited too
    with _threads.limited(1), _threads.blas_threads(1):
        return fn(*args)


def _ignore_sigint():
    """SIGINT ignored in this process; returns the handler it replaced
    (None where signals cannot be set: not the main thread)."""
    if threading.current_thread() is not threading.main_thread():
        return None
    return signal.signal(signal.SIGINT, signal.SIG_IGN)


def check_workers(workers, option="--workers"):
    """`workers` if it is an int >= 1, else a `SettingsError`."""
    if not isinstance(workers, int) or isinstance(workers, bool) or \
            workers < 1:
        raise SettingsError(f"{option} {workers!r}: the number of worker "
                            f"processes must be an integer >= 1; found "
                            f"{workers!r}; e.g. {option} 2")
    return workers


def check_scheduler(scheduler):
    """``tcp://host:port`` (``host:port`` means tcp), else a
    `SettingsError`."""
    if isinstance(scheduler, str):
        scheduler = scheduler.rstrip("/")
    if isinstance(scheduler, str) and "://" not in scheduler and \
            scheduler.rpartition(":")[2].isdigit():
        scheduler = "tcp://" + scheduler
    if not isinstance(scheduler, str) or "://" not in scheduler or \
            not scheduler.rpartition(":")[2].isdigit():
        raise SettingsError(f"--scheduler {scheduler!r}: not an address; "
                            f"give one like tcp://127.0.0.1:8786")
    return scheduler


class Cluster:
    """Where the jobs run: an embedded `LocalCluster` or a scheduler.

    Parameters
    ----------
    workers : int
        Worker processes of the embedded cluster (one thread each);
        ignored with `scheduler`.
    scheduler : str, optional
        The address of an existing Dask scheduler (``tcp://host:8786`` or
        ``host:8786``); its workers must have this masndo.
    connect_timeout : float
        Seconds to wait for `scheduler` and its first worker.

    Raises
    ------
    SettingsError
        `workers` or `scheduler` is not valid.
    ClusterError
        On entering: no scheduler answers, it has no worker, or its
        workers do not run this masndo.
    """

    def __init__(self, workers=2, scheduler=None, connect_timeout=5.0):
        if scheduler is not None:
            self.scheduler = check_scheduler(scheduler)
        else:
            self.scheduler = None
            check_workers(workers)
        self.workers, self.connect_timeout = workers, connect_timeout
        self.client = self._local = None
        self._inflight = {}

    # -- connecting and closing -------------------------------------------

    def __enter__(self):
        self._environ = dict(os.environ)
        try:
            self.client, self._local = _connect(
                self.scheduler, self.workers, self.connect_timeout)
        except BaseException:
            _restore_environ(self._environ)
            raise
        return self

    def __exit__(self, exc_type, exc, tb):
        self.close(interrupted=exc_type is not None and
                   issubclass(exc_type, KeyboardInterrupt))
        return False

    def close(self, interrupted=False):
        """Close the client (and the embedded cluster); after a Ctrl-C
        (`interrupted`) with every Dask logger of this process silenced
        (the embedded cluster's scheduler and nannies live here)."""
        if self.client is None:
            return
        client, cluster, self.client, self._local = (self.client,
                                                     self._local, None, None)
        muted = _mute_dask_loggers() if interrupted else {}
        try:
            if cluster is not None:
                _quiet_shutdown(client, everything=interrupted)
        finally:
            try:
                client.close()
            finally:
                try:
                    if cluster is not None:
                        cluster.close()
                finally:
                    if cluster is not None:
                        _restore_environ(self._environ)
                    for lg, level in muted.items():
                        lg.setLevel(level)

    @property
    def threads(self):
        """Worker threads of the cluster (jobs that can run at once)."""
        if self._local is not None:
            return self.workers
        info = self.client.scheduler_info().get("workers", {})
        return max(1, sum(w.get("nthreads", 1) for w in info.values()))

    # -- running ----------------------------------------------------------

    def run(self, jobs, limit=None):
        """Submit `jobs`; returns an iterator of a `Finished` for each job,
        in the order they finish.

        Parameters
        ----------
        jobs : iterable of Job
        limit : int, optional
            At most this many jobs submitted at once (the next is
            submitted as one finishes); None submits all now.  With
            ``limit=cluster.threads`` the jobs submitted are the jobs
            running (`running`), started in the order given.

        Jobs not finished when the iteration stops (an exception, a
        Ctrl-C, a ``break``) are cancelled.
        """
        from dask.distributed import as_completed
        if self.client is None:
            raise ClusterError("Cluster.run: the cluster is not open; call "
                               "it inside `with Cluster(...) as cluster:`")
        pending = iter(list(jobs))
        limit = None if limit is None else max(1, int(limit))
        flow = as_completed()
        self._inflight = inflight = {}

        def submit():
            job = next(pending, None)
            if job is None:
                return False
            fut = self.client.submit(one_thread, job.fn, *job.args,
                                     key=job.key, pure=False)
            inflight[fut] = job.name
            flow.add(fut)
            return True

        while (limit is None or len(inflight) < limit) and submit():
            pass
        return self._collect(flow, inflight, submit)

    def _collect(self, flow, inflight, submit):
        try:
            for fut in flow:
                name = inflight.pop(fut)
                try:
                    value, error = fut.result(), None
                except Exception as exc:            # handed to the caller
                    value, error = None, exc
                fut.release()
                submit()
                yield Finished(name, value, error)
        finally:
            left = list(inflight)
            inflight.clear()
            if left and self.client is not None:
                try:
                    self.client.cancel(left)
                except Exception:           # the scheduler gone: no matter
                    pass

    def running(self):
        """The names of the jobs submitted and not finished, in the order
        they were submitted."""
        return list(self._inflight.values())


# -- helpers ------------------------------------------------------------------

def _connect(scheduler, workers, connect_timeout):
    """``(client, cluster or None)``: a client of `scheduler` (checked),
    or of a new embedded cluster."""
    from dask.distributed import Client, LocalCluster
    if scheduler:
        try:
            client = Client(scheduler, timeout=connect_timeout)
        except (OSError, TimeoutError) as exc:
            raise ClusterError(
                f"--scheduler {scheduler}: no Dask scheduler answered within "
                f"{connect_timeout:g} s ({type(exc).__name__}); start one "
                f"(`dask scheduler`, then `dask worker {scheduler}`) or "
                f"leave out --scheduler to run on this machine") from None
        try:
            client.wait_for_workers(1, timeout=connect_timeout)
        except (OSError, TimeoutError):
            client.close()
            raise ClusterError(
                f"--scheduler {scheduler}: the scheduler answers but has no "
                f"worker; start some (`dask worker {scheduler}`)") from None
        try:
            _check_workers(client)
        except BaseException:
            client.close()
            raise
        return client, None
    import dask
    # SIGINT blocked in this thread while the cluster starts: the thread
    # of its event loop, started now, inherits the mask, and so do the
    # worker processes it spawns (through exec: not even their start-up
    # sees a Ctrl-C, and their preload, `dask_setup`, then ignores it); a
    # Ctrl-C meanwhile waits, and is raised here once the cluster is up
    blocked = _block_sigint()
    cluster = None
    try:
        try:
            with dask.config.set(QUIET):
                cluster = LocalCluster(n_workers=workers,
                                       threads_per_worker=1, processes=True,
                                       dashboard_address=":0",
                                       silence_logs=logging.ERROR)
        finally:
            if blocked:
                signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
        return Client(cluster), cluster
    except BaseException as exc:
        if cluster is not None:
            muted = _mute_dask_loggers() if isinstance(
                exc, KeyboardInterrupt) else {}
            try:
                cluster.close()
            finally:
                for lg, level in muted.items():
                    lg.setLevel(level)
        raise


def _block_sigint():
    """SIGINT blocked in this thread if it is the main thread (where
    Python handles signals); True if it was blocked here."""
    if threading.current_thread() is not threading.main_thread() or \
            not hasattr(signal, "pthread_sigmask"):       # not POSIX
        return False
    from multiprocessing import resource_tracker
    # started first: starting it unblocks SIGINT in the thread that does
    # (multiprocessing.resource_tracker.ensure_running)
    resource_tracker.ensure_running()
    was = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    return signal.SIGINT not in was


def _silence_worker(everything=False):
    logging.getLogger("distributed.worker").setLevel(logging.CRITICAL)
    if everything:
        _mute_dask_loggers()


def _quiet_shutdown(client, everything=False):
    """Before the embedded cluster closes: a worker whose heartbeat
    crosses the scheduler's shutdown logs a harmless traceback
    (dask/distributed#7105); its errors no longer matter then.  After a
    Ctrl-C (`everything`), every Dask logger of the workers is
    silenced."""
    try:
        client.run(_silence_worker, everything, on_error="ignore")
    except Exception:                   # the scheduler gone: no matter
        pass


def _mute_dask_loggers():
    """Every distributed (and tornado) logger of this process set above
    CRITICAL; returns ``{logger: its level}`` to put back."""
    names = [n for n in list(logging.root.manager.loggerDict)
             if n.split(".")[0] in ("distributed", "tornado")]
    saved = {}
    for n in ["distributed", "tornado"] + names:
        lg = logging.getLogger(n)
        if lg not in saved:
            saved[lg] = lg.level
            lg.setLevel(logging.CRITICAL + 1)
    return saved


def _restore_environ(saved):
    """Dask's nannies write their workers' variables (OMP_NUM_THREADS,
    MALLOC_TRIM_THRESHOLD_, ...) into this process's environment and
    leave them there; put it back as it was."""
    for k in set(os.environ) - set(saved):
        del os.environ[k]
    for k, v in saved.items():
        if os.environ.get(k) != v:
            os.environ[k] = v


def _worker_masndo():
    from masndo import __version__
    return __version__


def _check_workers(client):
    """Refuse a cluster whose workers lack the client's masndo version
    (``masndo.__version__``, asked of every worker; one without masndo
    cannot even run the question); warn where numpy, scipy, control or
    numba differ (the numbers may differ in their last digits)."""
    import warnings
    from masndo import __version__
    wrong = []
    answers = client.run(_worker_masndo, on_error="return")
    for addr, v in sorted(answers.items()):
        if isinstance(v, BaseException):
            wrong.append(f"{addr} has no masndo ({type(v).__name__}: {v})")
        elif v != __version__:
            wrong.append(f"{addr} has masndo {v}")
    if wrong:
        raise ClusterError(
            f"the cluster's workers do not run this masndo ({__version__}):"
            f" {'; '.join(wrong[:5])}{'; ...' if len(wrong) > 5 else ''}; "
            f"install the same masndo on every worker")
    others = list(CHECKED[1:])
    versions = client.get_versions(packages=others)
    mine = versions["client"]["packages"]
    differ = []
    for addr, info in sorted(versions["workers"].items()):
        theirs = (info or {}).get("packages", {})
        for p in others:
            if theirs.get(p) != mine.get(p):
                differ.append(f"{addr} has {p} {theirs.get(p) or '(none)'}")
    if differ:
        warnings.warn(
            f"the cluster's packages differ from this machine's "
            f"({', '.join(f'{p} {mine.get(p)}' for p in others)}): "
            f"{'; '.join(differ[:5])}{'; ...' if len(differ) > 5 else ''}"
            f"; results may differ in their last digits from runs here",
            stacklevel=4)
