"""The ``masndo`` command line.

::

    masndo reproduce [--out DIR]               the paper's figures and report
    masndo simulate SCENARIO --out DIR [--plot] [--protocol P] [--no-ndo]
                    [--engine auto|interconnect|fused]
    masndo check SCENARIO                      the design check (Eq. 11, Thm 1)
    masndo models                              the shipped agent models
    masndo export-fmu MODEL --out FILE.fmu [--param k=v ...] [--cs-step H]
    masndo export-fmu --network SCENARIO --out FILE.fmu [--cs-step H]
    masndo export-fmu --controller SCENARIO --agent A2 --out FILE.fmu
    masndo verify-fmu MODEL FILE.fmu [--scenario S] [--agents A1,A2] [--tol]
    masndo sample-study SCENARIO --steps H1,H2,... --out DIR [--fmu FILE.fmu]
    masndo compare SCENARIO --protocols P1,P2 --out DIR [--delays 0,2]
                   [--loss 0,0.1] [--trigger 0,0.01] [--u-max 2] [--step H]
                   [--delay-margin] [--trigger-savings]  protocols compared
    masndo linearize SCENARIO --times T1,T2,... | START:STOP:STEP --out DIR
    masndo bench [--sizes 10,100,1000,10000] [--runs 1000] [--horizon 20]
    masndo sweep SWEEP.toml --out DIR [--workers N | --scheduler ADDR]
                 [--timeseries]          a parameter sweep on Dask (resumes)
    masndo sweep-report DIR [--metric M] the sweep's figures and best settings

``SCENARIO`` is a TOML file or the name of a shipped scenario (``paper``,
``coulomb_arms``).
Any masndo error (a bad scenario file, a bad graph, a bad option value, a
simulation that blows up) and any file or folder named on the command line
that cannot be read or written prints ``masndo: error: <message>`` on
stderr (a list of problems follows, one per indented line) and exits with
status 2, having written nothing.  Every command that writes checks that
its output can be written before it computes anything.  Long runs show
progress on stderr; output into a pipe closed early (``| head``) ends
quietly with status 1.
"""

import argparse
import json
import os
import sys

__all__ = ["main", "build_parser"]

_EXIT_ERROR = 2

# The parser is built from light constants so that `masndo --version` and
# `masndo --help` load neither python-control nor NumPy; tests/test_cli.py
# checks that each equals the value of the module it stands for.

#: `masndo.blocks.PROTOCOLS`.
PROTOCOLS = ("corrected", "leader_observer", "paper")
#: `masndo.io.scenario.SHIPPED`.
SHIPPED = ("paper", "coulomb_arms")
#: `masndo.io.scenario.ENGINES`.
ENGINES = ("auto", "interconnect", "fused")
#: `masndo.fmu.export.DEFAULT_CS_STEP` (seconds).
DEFAULT_CS_STEP = 0.001
#: `masndo.studies.compare.MAX_DELAY` (samples).
COMPARE_MAX_DELAY = 64
#: The default ``--metric`` of ``sweep-report``, one of
#: `masndo.loop.metrics.METRIC_KEYS`.
DEFAULT_METRIC = "tracking_error_max_after"

#: The operating-system errors on a file or folder the user named, reported
#: like a masndo error (one message, exit status 2) rather than a traceback.
_FILE_ERRORS = (FileNotFoundError, PermissionError, IsADirectoryError,
                NotADirectoryError)

#: How the positional arguments are named in messages.
_POSITIONAL = {"scenario": "SCENARIO", "model": "MODEL", "fmu": "FILE.fmu",
               "sweep": "SWEEP.toml", "dir": "DIR"}


def build_parser():
    """The `argparse.ArgumentParser` of the ``masndo`` command."""
    from masndo import __version__

    parser = argparse.ArgumentParser(
        prog="masndo",
        description="Distributed cooperative anti-disturbance control (NDO + "
                    "dynamic surface control) of strict-feedback MIMO "
                    "multi-agent systems: simulate scenarios, check designs "
                    "and reproduce Jin et al. (2023).")
    parser.add_argument("--version", action="version",
                        version=f"masndo {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND",
                                required=True)
    scen_help = (f"a scenario TOML file, or the name of a shipped scenario "
                 f"({', '.join(SHIPPED)})")

    p = sub.add_parser(
        "reproduce", help="run the paper's scenario (both protocols, with "
                          "and without NDO) and write figures and a report",
        description="Run the paper's scenario with both protocols, each with"
                    " and without the NDO (4 runs in parallel), and write "
                    "PNG figures after the paper's Figs. 2-7, each run's "
                    "timeseries.csv and metrics.json, report.json and "
                    "report.md (the paper's claims, measured, with "
                    "verdicts).  The runs go to an embedded Dask cluster "
                    "of --workers processes.")
    p.add_argument("--out", default="reproduction", metavar="DIR",
                   help="output directory (default: ./reproduction); it "
                        "must not exist, be empty, or hold an earlier "
                        "reproduction, which is replaced")
    p.add_argument("--workers", type=int, default=2, metavar="N",
                   help="worker processes (default: 2)")
    p.add_argument("--quiet", action="store_true",
                   help="no progress on stderr")
    p.set_defaults(func=_cmd_reproduce)

    p = sub.add_parser(
        "simulate", help="simulate a scenario and write timeseries.csv and "
                         "metrics.json",
        description="Simulate a scenario with its own simulation settings; "
                    "write timeseries.csv and metrics.json into DIR (and "
                    "PNG figures with --plot) and print the metrics.")
    p.add_argument("scenario", metavar="SCENARIO", help=scen_help)
    p.add_argument("--out", required=True, metavar="DIR",
                   help="output directory (created; existing files of the "
                        "same names are replaced)")
    p.add_argument("--plot", action="store_true",
                   help="also write the PNG figures (paper Figs. 2-6)")
    p.add_argument("--protocol", choices=PROTOCOLS, default=None,
                   help="override the scenario's protocol")
    p.add_argument("--no-ndo", action="store_true",
                   help="run without the disturbance observers (Dhat = 0)")
    p.add_argument("--engine", choices=ENGINES,
                   default="auto",
                   help="interconnect: the python-control blocks; fused: "
                        "the same loop as one compiled right-hand side and "
                        "integrator (native plants, continuous loop); auto "
                        "(default): fused from 200 agents on")
    p.add_argument("--quiet", action="store_true",
                   help="no progress on stderr")
    p.set_defaults(func=_cmd_simulate)

    p = sub.add_parser(
        "check", help="print the design check (lambda_max(Delta), Eq. 11, "
                      "Theorem 1)",
        description="Print lambda_max(Delta), the gain condition of Eq. 11 "
                    "and each condition of Theorem 1 (kappa > 0 in Eq. 39) "
                    "with its value, threshold and whether it holds.  Exits "
                    "0 whether or not the conditions hold.")
    p.add_argument("scenario", metavar="SCENARIO", help=scen_help)
    p.add_argument("--json", action="store_true",
                   help="print the report as JSON")
    p.add_argument("--k", type=float, default=2.0,
                   help="the k_i of Eq. 11 (default: 2, as in the paper)")
    p.set_defaults(func=_cmd_check)

    p = sub.add_parser(
        "models", help="list the shipped agent models",
        description="List the shipped agent models with their order n, "
                    "outputs m, inputs s and a one-line description.")
    p.set_defaults(func=_cmd_models)

    p = sub.add_parser(
        "export-fmu", help="export an agent model as an FMI 2.0 FMU (Model "
                           "Exchange and Co-Simulation)",
        description="Generate C from the model's symbolic definition, "
                    "compile it with the system C compiler ($CC or gcc) and "
                    "write an FMI 2.0 FMU with Model Exchange and "
                    "Co-Simulation, sources/ and documentation.  Variables "
                    "are named like the native plant block's signals: "
                    "inputs u[k] and dq[l], outputs xq[l] (the states) and "
                    "Dq[l] (compound disturbances).")
    p.add_argument("model", metavar="MODEL", nargs="?", default=None,
                   help="a shipped model (see `masndo models`): its plant; "
                        "or give --network or --controller instead")
    p.add_argument("--network", metavar="SCENARIO", default=None,
                   help="export the whole closed loop of a scenario (file or "
                        "shipped name): plants, controllers, graph, leader "
                        "and disturbances (as parameters), additive "
                        "disturbance inputs; outputs as the closed loop's")
    p.add_argument("--controller", metavar="SCENARIO", default=None,
                   help="export one agent's controller (--agent) of a "
                        "scenario: inputs its plant's states, its "
                        "neighbours' messages and the leader's signals; "
                        "outputs u, its messages and diagnostics")
    p.add_argument("--agent", metavar="NAME", default=None,
                   help="the agent whose controller --controller exports "
                        "(e.g. A2)")
    p.add_argument("--out", required=True, metavar="FILE.fmu",
                   help="the FMU to write (replaced if it exists)")
    p.add_argument("--param", action="append", default=[], metavar="K=V",
                   help="a parameter's start value, e.g. --param c=0.2 "
                        "(repeatable; defaults: the model's)")
    p.add_argument("--cs-step", type=float, default=None, metavar="H",
                   help=f"the Co-Simulation RK4 sub-step in seconds "
                        f"(default: {DEFAULT_CS_STEP:g})")
    p.add_argument("--continuous", action="store_true",
                   help="with --network or --controller: accept a scenario "
                        "with [sampling] and export its continuous loop "
                        "(masndo runs that scenario sampled; the FMU does "
                        "not sample); refused without this option")
    p.set_defaults(func=_cmd_export_fmu)

    p = sub.add_parser(
        "verify-fmu", help="prove an FMU plant swap: the closed loop native "
                           "and with the FMU, side by side",
        description="Run a scenario twice with the same solver settings, "
                    "once with its native plants and once with the plants "
                    "of the agents whose model is MODEL (or --agents) "
                    "replaced by FILE.fmu, and report the largest "
                    "differences in y, u and Dhat.  Exit status 0 if "
                    "max |dy| <= --tol, 1 if not, 2 on error.")
    p.add_argument("model", metavar="MODEL",
                   help="the model the FMU was exported from")
    p.add_argument("fmu", metavar="FILE.fmu", help="an FMI 2.0 or 3.0 "
                   "Model Exchange FMU with masndo's variable names")
    p.add_argument("--scenario", default="paper", metavar="SCENARIO",
                   help="the scenario to run (default: paper)")
    p.add_argument("--agents", default=None, metavar="A1,A2",
                   help="the agents to swap (default: every agent of "
                        "model MODEL)")
    p.add_argument("--tol", type=float, default=1e-6,
                   help="pass threshold on max |y_native - y_fmu| "
                        "(default 1e-6)")
    p.add_argument("--rtol", type=float, default=1e-8,
                   help="solver rtol of both runs (default 1e-8)")
    p.add_argument("--atol", type=float, default=1e-10,
                   help="solver atol of both runs (default 1e-10)")
    p.add_argument("--horizon", type=float, default=None,
                   help="override the scenario's horizon (s)")
    p.add_argument("--json", action="store_true",
                   help="print the report as JSON")
    p.add_argument("--quiet", action="store_true",
                   help="no progress on stderr")
    p.set_defaults(func=_cmd_verify_fmu)

    p = sub.add_parser(
        "sample-study", help="run the loop sampled at several steps h and "
                             "show what each h costs in tracking",
        description="Run the scenario's loop in sampled form at each step h "
                    "(controllers, observers and filters discretised, "
                    "agents exchanging data every h seconds) and the "
                    "continuous loop as reference, and write "
                    "sample_study.csv/.md/.json and sample_study.png "
                    "(tracking and consensus errors against h) into DIR, "
                    "marking the h from which the loop no longer tracks "
                    "within 1 % (a loop that blows up is a result, not an "
                    "error).  With --fmu the agents' plants are an FMU, in "
                    "Co-Simulation by default (one fmi2DoStep per sample).")
    p.add_argument("scenario", metavar="SCENARIO", help=scen_help)
    p.add_argument("--steps", required=True, metavar="H1,H2,...",
                   help="the sample steps in seconds, e.g. "
                        "0.001,0.002,0.005,0.01,0.02")
    p.add_argument("--out", required=True, metavar="DIR",
                   help="output directory; it must not exist, be empty, or "
                        "hold an earlier sample study, which is replaced")
    p.add_argument("--fmu", default=None, metavar="FILE.fmu",
                   help="swap the plants of --agents (default: all) for "
                        "this FMI 2.0 or 3.0 FMU")
    p.add_argument("--agents", default=None, metavar="A1,A2",
                   help="the agents whose plant --fmu replaces (default: "
                        "every agent)")
    p.add_argument("--interface", choices=("co-simulation", "model-exchange"),
                   default="co-simulation",
                   help="the FMU interface to use (default: co-simulation)")
    p.add_argument("--start", action="append", default=[], metavar="K=V",
                   help="a start value of the Co-Simulation FMU, e.g. "
                        "--start cs_step=0.0005 (repeatable)")
    p.add_argument("--substeps", type=int, default=None, metavar="K",
                   help="RK4 steps per sample in the observers and the "
                        "native and Model Exchange plants (default: the "
                        "scenario's, else 1)")
    p.add_argument("--horizon", type=float, default=None,
                   help="override the scenario's horizon (s)")
    p.add_argument("--workers", type=int, default=2, metavar="N",
                   help="worker processes (default: 2)")
    p.add_argument("--quiet", action="store_true",
                   help="no progress on stderr")
    p.set_defaults(func=_cmd_sample_study)

    p = sub.add_parser(
        "compare", help="compare protocols, delays, losses, event "
                        "triggers and input bounds on one scenario",
        description="Run the scenario once per variant (the product of "
                    "--protocols, --delays, --loss, --trigger and --u-max) "
                    "and write compare.csv/.md/.json and compare.png "
                    "(tracking error and input over time) into DIR; with "
                    "--delay-margin, per protocol the largest delay (in "
                    "samples) that still tracks within 1 % of max |y_r| "
                    "(bisection; delay_margin.png); with --trigger-savings,"
                    " the largest event-trigger threshold that tracks and "
                    "the messages it saves (trigger_savings.png).  Delays, "
                    "losses and triggers need the sampled loop: the "
                    "scenario's [sampling] or --step.  More than a few runs "
                    "go to an embedded Dask cluster of --workers processes.")
    p.add_argument("scenario", metavar="SCENARIO", help=scen_help)
    p.add_argument("--protocols", required=True, metavar="P1,P2",
                   help="the protocols to compare, e.g. "
                        "corrected,leader_observer")
    p.add_argument("--delays", default="0", metavar="D1,D2",
                   help="delays in samples on every edge (default 0)")
    p.add_argument("--loss", default="0", metavar="P1,P2",
                   help="packet-loss probabilities in [0, 1) (default 0)")
    p.add_argument("--trigger", default="0", metavar="T1,T2",
                   help="absolute event-trigger thresholds >= 0 (default "
                        "0: every sample is sent)")
    p.add_argument("--u-max", default=None, metavar="U1,U2",
                   help="input bounds |u| <= U of every agent (none: the "
                        "scenario's; default: the scenario's)")
    p.add_argument("--step", type=float, default=None, metavar="H",
                   help="run every variant sampled at step H (s) (default:"
                        " the scenario's [sampling], else continuous)")
    p.add_argument("--substeps", type=int, default=None, metavar="K",
                   help="RK4 steps per sample (default: the scenario's, "
                        "else 1)")
    p.add_argument("--horizon", type=float, default=None,
                   help="override the scenario's horizon (s)")
    p.add_argument("--t-after", type=float, default=None, metavar="T",
                   help="override the scenario's t_after, the start of the "
                        "metrics' window (s)")
    p.add_argument("--delay-margin", action="store_true",
                   help="also find each protocol's delay margin")
    p.add_argument("--max-delay", type=int, default=COMPARE_MAX_DELAY,
                   metavar="D",
                   help=f"the largest delay (samples) the margin search "
                        f"tries (default {COMPARE_MAX_DELAY})")
    p.add_argument("--trigger-savings", action="store_true",
                   help="also find each protocol's largest trigger "
                        "threshold that tracks, and the messages saved")
    p.add_argument("--seed", type=int, default=None,
                   help="seed of the losses (default: the scenario's, "
                        "else 0)")
    p.add_argument("--out", required=True, metavar="DIR",
                   help="output directory; it must not exist, be empty, or "
                        "hold an earlier comparison, which is replaced")
    p.add_argument("--workers", type=int, default=2, metavar="N",
                   help="worker processes (default: 2)")
    p.add_argument("--quiet", action="store_true",
                   help="no progress on stderr")
    p.set_defaults(func=_cmd_compare)

    p = sub.add_parser(
        "linearize", help="linearise the closed loop along a simulated "
                          "trajectory: matrices and eigenvalues",
        description="Simulate the scenario's continuous loop up to the "
                    "last of --times, linearise it at each time (exact "
                    "Jacobians assembled from the blocks) and write "
                    "linearization.npz (times, A, B, C, D, operating "
                    "points, signal names, how each block was "
                    "linearised), eigenvalues.png (frozen-time "
                    "eigenvalues) and linearization.json (a summary) into "
                    "DIR.")
    p.add_argument("scenario", metavar="SCENARIO", help=scen_help)
    p.add_argument("--times", required=True, metavar="T1,T2,...",
                   help="the times in seconds, a list (0,1,2.5) or a range "
                        "START:STOP:STEP (0:20:0.1, STOP included)")
    p.add_argument("--out", required=True, metavar="DIR",
                   help="output directory; it must not exist, be empty, or "
                        "hold an earlier linearisation, which is replaced")
    p.add_argument("--protocol", choices=PROTOCOLS, default=None,
                   help="override the scenario's protocol")
    p.add_argument("--no-ndo", action="store_true",
                   help="run without the disturbance observers")
    p.add_argument("--quiet", action="store_true",
                   help="no progress on stderr")
    p.set_defaults(func=_cmd_linearize)

    p = sub.add_parser(
        "bench", help="the fast-path benchmark: fused against interconnect, "
                      "large networks, a Monte Carlo batch",
        description="Run the paper scenario on the plain interconnect, the "
                    "one-pass interconnect and the fused path; rings of N "
                    "followers on the fused path; and a Monte Carlo of the "
                    "paper scenario as one fused batch.  Each case runs in "
                    "its own process; prints wall time, evaluations, time "
                    "per evaluation, peak memory, ratios and the growth "
                    "exponent in N.  The full default takes a few minutes.")
    p.add_argument("--sizes", default="10,100,1000,10000", metavar="N,...",
                   help="ring sizes (default 10,100,1000,10000)")
    p.add_argument("--runs", type=int, default=1000, metavar="R",
                   help="Monte Carlo runs (default 1000; 0 skips)")
    p.add_argument("--horizon", type=float, default=20.0,
                   help="simulated time of every case (default 20 s)")
    p.add_argument("--record", metavar="FILE.json",
                   help="also write the measurements, the command and the "
                        "machine to FILE.json (the documentation's figures "
                        "are read from docs/measured/bench.json)")
    p.set_defaults(func=_cmd_bench)

    p = sub.add_parser(
        "sweep", help="a parameter sweep or Monte Carlo study on Dask",
        description="Run the runs of a sweep file (a base scenario plus "
                    "[grid], [zip] and [random] parameters; see "
                    "masndo.studies.sweeps.spec) on an embedded Dask "
                    "LocalCluster, or on an existing cluster with "
                    "--scheduler.  Each "
                    "run's row (parameters, metrics, status, error) goes "
                    "to DIR/results.csv as its task finishes; re-running "
                    "the same command skips the runs already there.")
    p.add_argument("sweep", help="the sweep file (TOML)")
    p.add_argument("--out", required=True, metavar="DIR",
                   help="the results folder (created; resumed if it holds "
                        "this sweep's results)")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="local worker processes (default: the cores)")
    p.add_argument("--scheduler", default=None, metavar="ADDR",
                   help="an existing Dask scheduler, e.g. "
                        "tcp://10.0.0.5:8786 (instead of a local cluster)")
    p.add_argument("--timeseries", action="store_true",
                   help="also keep each run's outputs "
                        "(DIR/timeseries/<run>.npz; runs one by one)")
    p.add_argument("--connect-timeout", type=float, default=5.0,
                   metavar="S", help="seconds to wait for --scheduler "
                                     "(default 5)")
    p.add_argument("--quiet", action="store_true",
                   help="no progress bar on stderr")
    p.set_defaults(func=_cmd_sweep)

    p = sub.add_parser(
        "sweep-report", help="figures and the best settings of a sweep",
        description="Read DIR/results.csv and write DIR/report/: the "
                    "metric's distribution, the metric against each swept "
                    "parameter (median and spread over the Monte Carlo "
                    "draws), heat maps over each pair of numeric "
                    "parameters with failed runs marked, and report.md "
                    "with the best settings.")
    p.add_argument("dir", help="a folder written by `masndo sweep`")
    p.add_argument("--metric", default=DEFAULT_METRIC,
                   help=f"the metric to rank and map (default "
                        f"{DEFAULT_METRIC})")
    p.add_argument("--best", type=int, default=10, metavar="K",
                   help="rows in the best-settings table (default 10)")
    p.set_defaults(func=_cmd_sweep_report)
    return parser


def main(argv=None):
    """Run the command line; returns the exit status.

    A masndo error, or a file or folder the user named that cannot be read
    or written, prints ``masndo: error: <message>`` on stderr and returns
    2; a closed output pipe (``masndo check paper --json | head -1``) ends
    quietly.

    Parameters
    ----------
    argv : list of str, optional
        The arguments (``sys.argv[1:]`` by default).
    """
    from masndo.errors import MasndoError
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        status = args.func(args) or 0
        sys.stdout.flush()              # a closed pipe fails here, not at exit
        return status
    except BrokenPipeError:
        _silence_stdout()
        return 1
    except MasndoError as exc:
        _print_error(str(exc) or type(exc).__name__)
        return _EXIT_ERROR
    except _FILE_ERRORS as exc:
        if exc.filename is None:        # not about a path: a bug, show it
            raise
        _print_error(_file_message(exc, args))
        return _EXIT_ERROR
    except KeyboardInterrupt:
        print("masndo: interrupted", file=sys.stderr)
        return 130


def _print_error(message):
    """``masndo: error: <first line>``, then any problem list, one problem
    per indented line."""
    if message.startswith("  - "):              # a list without a header
        count = sum(ln.startswith("  - ") for ln in message.splitlines())
        message = f"{count} problems:\n{message}"
    print(f"masndo: error: {message}", file=sys.stderr)


def _silence_stdout():
    """After a `BrokenPipeError`: point stdout at devnull so that the
    interpreter's final flush does not fail again (as the Python docs
    recommend for SIGPIPE)."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError, AttributeError):
        pass                            # stdout is not a file (captured)


def _file_message(exc, args):
    """One line for an `OSError` on a path: which argument, which path,
    what is wrong and what to do."""
    path = os.fsdecode(exc.filename)
    label = _argument_of(path, args)
    where = f"{label} {path!r}" if label else repr(path)
    if isinstance(exc, FileNotFoundError):
        what, fix = ("does not exist (or a folder above it does not)",
                     "check the path")
    elif isinstance(exc, PermissionError):
        what, fix = ("cannot be accessed: permission denied",
                     "choose a path you may read and write, or change its "
                     "permissions")
    elif isinstance(exc, IsADirectoryError):
        what, fix = "is a folder where a file is expected", "give a file"
    else:
        what, fix = ("has a part that is a file where a folder is expected",
                     "give a path whose parents are folders")
    return f"{where}: {what} ({exc.strerror}); {fix}"


def _argument_of(path, args):
    """The option (``--out``) or positional argument (``SCENARIO``) whose
    value is `path` or a folder holding it; None if none is."""
    target = os.path.abspath(path)
    for dest, value in sorted(vars(args).items()):
        if not isinstance(value, str) or not value or dest == "command":
            continue
        mine = os.path.abspath(value)
        if target == mine or target.startswith(mine.rstrip(os.sep) + os.sep):
            return _POSITIONAL.get(dest, "--" + dest.replace("_", "-"))
    return None


def _check_workers(workers):
    """Refuse ``--workers`` below 1 (None: the command's default), by the
    one check of `masndo.studies.parallel.check_workers`."""
    if workers is not None:
        from masndo.studies.parallel import check_workers
        check_workers(workers, "--workers")


def _check_number(value, option, what, example, positive=False):
    """Refuse an option that is not a finite number (> 0 with
    `positive`), with the one number check (`masndo.problems`) and the
    option's name."""
    from masndo.errors import SettingsError
    from masndo.problems import Problems
    p = Problems(option, SettingsError)
    p.number(option, value, positive=positive,
             fix=f"{what}, e.g. {example}")
    if len(p):
        raise SettingsError(p.items)


def _check_out(path, what="--out"):
    """Refuse an output path that cannot be written, before any work."""
    from masndo.outputs import check_writable
    check_writable(path, what)


# -- commands -----------------------------------------------------------------

def _cmd_reproduce(args):
    _check_workers(args.workers)
    _check_out(args.out)
    from masndo.studies.reproduce import reproduce
    rep = reproduce(args.out, progress=not args.quiet, workers=args.workers)
    print(f"wrote {os.path.abspath(args.out)} "
          f"({rep['timing']['wall_time_s']:.1f} s)")
    for c in rep["claims"]:
        verdicts = ", ".join(f"{p}: {v}" for p, v in c["verdict"].items())
        print(f"  claim {c['id']:<3} {verdicts}")
    return 0


def _cmd_simulate(args):
    from masndo.loop.simulate import SimulationResult
    from masndo.outputs import OutputDirectory
    out = os.path.abspath(args.out)
    # refused before the run: a file, a foreign folder, an unwritable place
    OutputDirectory(out, SimulationResult.SAVE_GENERATOR, "metrics.json",
                    what="--out")
    from masndo.io.scenario import load_scenario
    sc = load_scenario(args.scenario)
    sc = sc.with_options(protocol=args.protocol,
                         use_ndo=False if args.no_ndo else None)
    res = sc.run(progress=not args.quiet, engine=args.engine)
    names = ["timeseries.csv", "metrics.json"]
    writers = []
    if args.plot:
        from masndo.io.plot import plot_result
        writers.append(lambda directory: names.extend(
            os.path.basename(p) for p in plot_result(res, directory)))
    res.save(out, writers=writers)
    net = sc.network
    loop = (f"sampled at h = {sc.sampling['step']:g} s" if sc.sampling
            else "continuous")
    loop += f", {res.settings.get('engine', 'interconnect')} engine"
    print(f"scenario {sc.name!r}: protocol {net.protocol!r}, NDO "
          f"{'on' if net.use_ndo else 'off'}, {loop}, horizon "
          f"{sc.simulation['horizon']:g} s")
    built = _compile_note(res)
    if built:
        print(built)
    metrics = res.metrics
    width = max(map(len, metrics))
    for k, v in metrics.items():
        print(f"  {k:<{width}}  {_fmt(v)}")
    msgs = getattr(res, "messages", None)
    if msgs is not None:            # every sampled run counts its messages
        print(f"  {'messages':<{width}}  sent {msgs['sent']} / possible "
              f"{msgs['possible']}, delivered {msgs['delivered']}")
    events = list(getattr(res, "events", ()))
    if "events" in res.settings:
        kinds = {}
        for ev in events:
            kinds[ev.kind] = kinds.get(ev.kind, 0) + 1
        detail = ", ".join(f"{n} {k}" for k, n in kinds.items())
        print(f"events: {len(events)}" + (f" ({detail})" if detail
                                          else ""))
    if getattr(res, "terminated", None) is not None:
        print(f"terminated early: {res.settings['terminated']}")
    if events:
        names.append("events.csv")
    print(f"wrote {', '.join(names)} to {out}")
    return 0


def _cmd_check(args):
    from masndo.analysis.design import check_design
    from masndo.io.scenario import load_scenario
    _check_number(args.k, "--k", "the k_i of Eq. (11)", "--k 2")
    sc = load_scenario(args.scenario)
    rep = check_design(sc.network, k=args.k)
    if args.json:
        print(json.dumps(rep.to_dict(), indent=2))
    else:
        print(f"scenario {sc.name!r}")
        print(rep.to_text())
    return 0


def _cmd_models(args):
    from masndo.models import MODELS
    rows = [(name, str(cls.n), str(cls.m), str(cls.s), cls.description)
            for name, cls in sorted(MODELS.items())]
    head = ("model", "n", "m", "s", "description")
    w = [max(len(r[j]) for r in rows + [head]) for j in range(4)]
    fmt = f"{{:<{w[0]}}}  {{:>{w[1]}}}  {{:>{w[2]}}}  {{:>{w[3]}}}  {{}}"
    print(fmt.format(*head))
    for r in rows:
        print(fmt.format(*r))
    return 0


def _key_values(items, flag, example):
    """``["k=v", ...]`` of a repeatable option as ``{k: float(v)}``; every
    bad item is listed."""
    from masndo.errors import SettingsError
    out, problems = {}, []
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            problems.append(f"{flag} {item!r} must be NAME=VALUE, e.g. "
                            f"{flag} {example}")
            continue
        try:
            out[key.strip()] = float(value)
        except ValueError:
            problems.append(f"{flag} {item!r}: the value {value!r} is not "
                            f"a number; e.g. {flag} {example}")
    if problems:
        raise SettingsError(problems, header=None if len(problems) == 1
                            else f"{len(problems)} bad {flag} values:")
    return out


def _select_agents(net, agents, scenario, model=None):
    """The agents named by ``--agents A1,A2``; without it, every agent of
    `model` (or every agent if `model` is None)."""
    from masndo.errors import FMUError, UnknownNameError
    if agents:
        chosen = [a.strip() for a in agents.split(",") if a.strip()]
        unknown = [a for a in chosen if a not in net.names]
        if unknown:
            raise UnknownNameError(f"--agents: no agent(s) {unknown} in "
                                   f"scenario {scenario!r}; its agents are "
                                   f"{net.names}")
        return chosen
    if model is None:
        return list(net.names)
    chosen = [nm for nm, ag in zip(net.names, net.agents)
              if ag.model.name == model]
    if not chosen:
        raise FMUError(f"scenario {scenario!r} has no agent of model "
                       f"{model!r}; give --scenario or --agents")
    return chosen


def _cmd_export_fmu(args):
    chosen = [opt for opt, v in (("MODEL", args.model),
                                 ("--network", args.network),
                                 ("--controller", args.controller))
              if v is not None]
    problems = []
    if len(chosen) != 1:
        problems.append(f"give exactly one of MODEL, --network SCENARIO and "
                        f"--controller SCENARIO (given: "
                        f"{', '.join(chosen) or 'none'}); e.g. `masndo "
                        f"export-fmu --network paper --out loop.fmu`")
    if args.controller is not None and args.agent is None:
        problems.append("--controller needs --agent NAME (the agent whose "
                        "controller to export, e.g. --agent A2)")
    if args.agent is not None and args.controller is None:
        problems.append("--agent is used only with --controller SCENARIO")
    if args.continuous and args.network is None and args.controller is None:
        problems.append("--continuous is used only with --network or "
                        "--controller SCENARIO (a scenario with [sampling])")
    if (args.network or args.controller) and args.param:
        problems.append("--param sets a plant export's model parameters; "
                        "the scenario's values are the network and "
                        "controller FMUs' parameter start values (set "
                        "them in the scenario file, or with fmi2SetReal)")
    if problems:
        from masndo.errors import SettingsError
        raise SettingsError(problems, header="masndo export-fmu:")
    _check_out(args.out)
    cs_step = DEFAULT_CS_STEP if args.cs_step is None else args.cs_step
    if args.network is not None or args.controller is not None:
        from masndo.fmu.network_export import (export_controller_fmu,
                                               export_network_fmu)
        from masndo.io.scenario import load_scenario
        options = {"cs_step": "--cs-step", "continuous": "--continuous"}
        if args.network is not None:
            path = export_network_fmu(load_scenario(args.network), args.out,
                                      cs_step=cs_step,
                                      continuous=args.continuous,
                                      options=options)
            print(f"wrote {path} (the closed loop of scenario "
                  f"{args.network!r}, FMI 2.0 Model Exchange and "
                  f"Co-Simulation, cs_step {cs_step:g} s)")
        else:
            path = export_controller_fmu(load_scenario(args.controller),
                                         args.agent, args.out,
                                         cs_step=cs_step,
                                         continuous=args.continuous,
                                         options=options)
            print(f"wrote {path} (the controller of agent {args.agent} of "
                  f"scenario {args.controller!r}, FMI 2.0 Model Exchange "
                  f"and Co-Simulation, cs_step {cs_step:g} s)")
        return 0
    params = _key_values(args.param, "--param", "c=0.2")
    from masndo.fmu.export import export_fmu
    path = export_fmu(args.model, args.out, params=params, cs_step=cs_step,
                      options={"model": "MODEL", "path": "--out",
                               "cs_step": "--cs-step", "params": "--param"})
    print(f"wrote {path} (model {args.model!r}, FMI 2.0 Model Exchange and "
          f"Co-Simulation, cs_step {cs_step:g} s)")
    return 0


def _cmd_verify_fmu(args):
    _check_tolerances(args)
    from masndo.fmu.archive import check_fmu
    from masndo.io.scenario import load_scenario
    from masndo.studies.verify import verify_swap
    check_fmu(args.fmu)                 # a bad FMU fails before any run
    sc = load_scenario(args.scenario)
    agents = _select_agents(sc.network, args.agents, sc.name, args.model)
    rep = verify_swap(sc, {a: args.fmu for a in agents}, tol=args.tol,
                      rtol=args.rtol, atol=args.atol, horizon=args.horizon,
                      progress=not args.quiet)
    print(json.dumps(rep.to_dict(), indent=2) if args.json
          else rep.to_text())
    return 0 if rep.passed else 1


def _check_tolerances(args):
    """``--tol`` >= 0, ``--rtol`` and ``--atol`` > 0 (every bad one)."""
    import math
    from masndo.errors import SettingsError
    problems = [f"--{name} {value!r}: must be a finite number {rule}"
                for name, value, rule, ok in (
                    ("tol", args.tol, ">= 0", args.tol >= 0),
                    ("rtol", args.rtol, "> 0", args.rtol > 0),
                    ("atol", args.atol, "> 0", args.atol > 0))
                if not (ok and math.isfinite(value))]
    if problems:
        raise SettingsError(problems, header=None if len(problems) == 1
                            else f"{len(problems)} bad tolerances:")


def _cmd_sample_study(args):
    from masndo.errors import FMUError, SettingsError
    try:
        steps = [float(h) for h in args.steps.split(",") if h.strip()]
    except ValueError:
        raise SettingsError(f"--steps {args.steps!r} must be numbers "
                            f"separated by commas, e.g. --steps "
                            f"0.001,0.002,0.005") from None
    bad = [h for h in steps if not (h > 0 and h != float("inf"))]
    if not steps or bad:
        raise SettingsError(f"--steps {args.steps!r}: every step must be a "
                            f"finite number of seconds > 0"
                            + (f", found {bad}" if bad else "")
                            + "; e.g. --steps 0.001,0.002,0.005")
    _check_workers(args.workers)
    _check_out(args.out)
    from masndo.io.scenario import load_scenario
    from masndo.studies.sample_study import sample_study
    sc = load_scenario(args.scenario)
    from masndo.blocks.discretize import _check_step
    from masndo.problems import is_number
    horizon = sc.simulation["horizon"] if args.horizon is None else \
        args.horizon
    _check_step(min(steps), (sc.sampling or {}).get("substeps", 1)
                if args.substeps is None else args.substeps,
                horizon=horizon if is_number(horizon) else None,
                names={"h": "--steps", "substeps": "--substeps",
                       "horizon": "--horizon" if args.horizon is not None
                       else "simulation.horizon"})
    plants = {}
    start = _key_values(args.start, "--start", "cs_step=0.0005")
    if args.fmu is None:
        if args.agents or args.start:
            raise FMUError("--agents and --start choose where --fmu goes; "
                           "give --fmu FILE.fmu")
    else:
        from masndo.fmu.archive import check_fmu
        from masndo.loop.sampled import CoSimulationPlant
        cs = args.interface == "co-simulation"
        check_fmu(args.fmu, "CoSimulation" if cs else "ModelExchange")
        if start and not cs:
            raise FMUError("--start applies to --interface co-simulation "
                           "only; export the Model Exchange FMU with the "
                           "values you need (masndo export-fmu --param)")
        spec = CoSimulationPlant(os.path.abspath(args.fmu),
                                 start_values=start) if cs else \
            os.path.abspath(args.fmu)
        plants = {a: spec for a in _select_agents(sc.network, args.agents,
                                                  sc.name)}
    study = sample_study(sc, steps, args.out, plants=plants,
                         substeps=args.substeps, horizon=args.horizon,
                         workers=args.workers, progress=not args.quiet)
    with open(os.path.join(args.out, "sample_study.md")) as f:
        print(f.read())
    print(f"verdict: {study['verdict']['text']}")
    return 0


#: The most linearisation times ``--times`` may ask for.
_MAX_TIMES = 100_000


def _parse_times(text):
    """``--times`` as a sorted array of distinct times (s)."""
    import math
    import numpy as np
    from masndo.errors import SettingsError
    form = (f"--times {text!r} must be numbers separated by commas "
            f"(0,1,2.5) or START:STOP:STEP with STEP > 0 and STOP >= START "
            f"(0:20:0.1)")
    try:
        values = [float(v) for v in text.split(":" if ":" in text else ",")
                  if v.strip() or ":" in text]
    except ValueError:
        raise SettingsError(form) from None
    if not all(map(math.isfinite, values)):
        raise SettingsError(f"--times {text!r}: every number must be "
                            f"finite")
    if ":" in text:
        if len(values) != 3 or not (values[2] > 0 and values[1] >= values[0]):
            raise SettingsError(form)
        start, stop, step = values
        n = math.floor((stop - start) / step + 1e-9)
        if n + 1 > _MAX_TIMES:
            raise SettingsError(f"--times {text!r} asks for {n + 1} times; "
                                f"give at most {_MAX_TIMES} (a larger STEP)")
        times = start + step * np.arange(n + 1)         # none past STOP
    else:
        times = np.array(values)
    if times.size == 0 or np.any(times < 0):
        raise SettingsError(f"--times {text!r}: give one or more times >= 0")
    return np.unique(times)


def _cmd_compare(args):
    from masndo.errors import SettingsError
    from masndo.studies.compare import (
        COMPARE_OPTIONS, compare, parse_options)
    try:
        opts = parse_options(args.protocols, args.delays, args.loss,
                             args.trigger, args.u_max, step=args.step,
                             horizon=args.horizon, max_delay=args.max_delay)
        problems = []
    except SettingsError as exc:
        opts, problems = None, list(exc.problems)
    if args.substeps is not None and args.substeps < 1:
        problems.append(f"`--substeps` must be an integer >= 1; found "
                        f"{args.substeps}")
    try:
        _check_workers(args.workers)
    except SettingsError as exc:
        problems += list(exc.problems)
    if problems:
        n = len(problems)
        raise SettingsError(problems, header=f"masndo compare: {n} bad "
                                             f"option{'s' if n > 1 else ''}:")
    _check_out(args.out)
    opts.pop("max_delay")
    study = compare(args.scenario, out_dir=args.out, substeps=args.substeps,
                    t_after=args.t_after,
                    delay_margin=args.delay_margin,
                    trigger_savings=args.trigger_savings,
                    max_delay=args.max_delay, seed=args.seed,
                    workers=args.workers, progress=not args.quiet,
                    options=COMPARE_OPTIONS, **opts)
    with open(os.path.join(args.out, "compare.md")) as f:
        print(f.read())
    print(f"wrote {os.path.abspath(args.out)} "
          f"({study['timing']['wall_time_s']:.1f} s)")
    return 0


def _cmd_linearize(args):
    import shutil
    times = _parse_times(args.times)
    _check_out(args.out)
    import numpy as np
    from masndo.errors import ScenarioError
    from masndo.analysis.linearize import linearize_along
    from masndo.outputs import OutputDirectory
    from masndo.io.plot import plot_eigenvalues, save_figure
    from masndo.io.scenario import load_scenario
    from masndo.loop.simulate import simulate
    target = OutputDirectory(args.out, "masndo linearize",
                             "linearization.json")
    sc = load_scenario(args.scenario).with_options(
        protocol=args.protocol, use_ndo=False if args.no_ndo else None)
    if sc.sampling:
        raise ScenarioError("masndo linearize linearises the continuous "
                            "loop; remove [sampling] from the scenario")
    sim = dict(sc.simulation)
    dt = sim["dt"]
    horizon = dt * max(1, int(np.ceil(times[-1] / dt - 1e-9)))
    sim.update(horizon=horizon, t_after=0.0)
    tmp = target.partial()
    try:
        with sc.network.closed_loop() as loop:
            res = simulate(loop, progress=not args.quiet, **sim)
            lin = linearize_along(loop, res, timepts=times)
        lin.save(os.path.join(tmp, "linearization.npz"))
        save_figure(plot_eigenvalues(lin),
                    os.path.join(tmp, "eigenvalues.png"))
        ev = lin.eigenvalues()
        summary = {
            "generator": "masndo linearize", "scenario": sc.name,
            "protocol": sc.network.protocol, "ndo": sc.network.use_ndo,
            "times": times.tolist(), "states": len(lin.state_labels),
            "inputs": len(lin.input_labels),
            "outputs": len(lin.output_labels),
            "max_real_eigenvalue": ev.real[:, 0].tolist(),
            "methods": lin.methods}
        with open(os.path.join(tmp, "linearization.json"), "w") as f:
            json.dump(summary, f, indent=2)
        target.move_into_place(tmp)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    worst = int(np.argmax(ev.real[:, 0]))
    print(f"scenario {sc.name!r}: {len(times)} linearisation(s) of the "
          f"{len(lin.state_labels)}-state closed loop")
    print(f"  largest real part of a frozen-time eigenvalue: "
          f"{ev.real[worst, 0]:.6g} at t = {times[worst]:g} s")
    print("  blocks: " + ", ".join(
        f"{m} {sum(v == m for v in lin.methods.values())}"
        for m in sorted(set(lin.methods.values()))))
    print(f"wrote linearization.npz, eigenvalues.png, linearization.json to "
          f"{target.path}")
    return 0


def _cmd_bench(args):
    from masndo.errors import SettingsError
    try:
        sizes = [int(v) for v in args.sizes.split(",") if v.strip()]
    except ValueError:
        raise SettingsError(f"--sizes {args.sizes!r} must be integers "
                            f"separated by commas, e.g. 10,100,1000") \
            from None
    if not sizes or min(sizes) < 3:
        raise SettingsError(f"--sizes {args.sizes!r}: every ring needs at "
                            f"least 3 agents")
    if args.runs < 0 or not args.horizon > 3.0:
        raise SettingsError("--runs must be >= 0 and --horizon > 3 s (the "
                            "metrics start at t = 3 s)")
    if args.record:
        _check_out(args.record, "--record")
    from masndo.studies.bench import record, run_bench
    results = run_bench(sizes, args.runs, args.horizon)
    if args.record:
        record(results, args.record, sizes=sizes, runs=args.runs,
               horizon=args.horizon)
        print(f"wrote {args.record}")
    return 0


def _cmd_sweep(args):
    from masndo.errors import SettingsError
    if args.scheduler is not None and args.workers is not None:
        raise SettingsError("give --workers (a local cluster) or "
                            "--scheduler (an existing one), not both")
    if not args.connect_timeout > 0:
        raise SettingsError(f"--connect-timeout {args.connect_timeout}: "
                            f"must be > 0 seconds")
    _check_workers(args.workers)
    _check_out(args.out)
    from masndo.studies.sweeps import load_sweep, run_sweep
    sweep = load_sweep(args.sweep)
    workers = args.workers if args.workers is not None else \
        (os.cpu_count() or 1)
    store = run_sweep(sweep, args.out, workers=workers,
                      scheduler=args.scheduler, progress=not args.quiet,
                      timeseries=args.timeseries,
                      connect_timeout=args.connect_timeout)
    rows = store.rows.values()
    failed = sum(r["status"] != "done" for r in rows)
    n = len(store.rows)
    print(f"{n} run{'' if n == 1 else 's'} recorded ({failed} failed) in "
          f"{store.out / 'results.csv'}")
    return 0


def _cmd_sweep_report(args):
    _check_out(os.path.join(args.dir, "report"), "the report folder of DIR")
    from masndo.studies.sweeps.report import write_report
    path = write_report(args.dir, metric=args.metric, best=args.best)
    print(f"wrote {path}")
    return 0


def _compile_note(res):
    """What the fused engine's compiled kernels cost before the run: built
    now for this structure (numba compiled them) or loaded from the
    per-machine cache; None for other engines."""
    if res.settings.get("engine") != "fused" or \
            res.settings.get("backend") != "numba":
        return None
    comp = res.loop.compiled
    misses = sum(sum(getattr(comp.module, f).stats.cache_misses.values())
                 for f in ("rhs", "outputs_at", "integrate")
                 if hasattr(getattr(comp.module, f, None), "stats"))
    where = os.path.dirname(os.path.abspath(comp.module.__file__))
    if misses:
        return (f"compiled kernels: built for this structure in "
                f"{comp.compile_s:.1f} s, cached in {where} (later runs "
                f"load them)")
    return (f"compiled kernels: loaded from the cache in "
            f"{comp.compile_s:.2f} s ({where})")


def _fmt(v):
    if v is None:
        return "never"
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, dict):
        return json.dumps(v)
    return str(v)
