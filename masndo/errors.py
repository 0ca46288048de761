"""Exceptions raised by masndo.

Each subclasses a builtin so callers can catch either (as python-control's
``ControlDimension(ValueError)`` does).  Validators collect every problem they
find and raise once; the problems are kept on the exception as data.
"""

__all__ = [
    "MasndoError", "ModelError", "GraphError", "ScenarioError",
    "DimensionError", "SimulationError", "FMUError", "FMICallError",
    "SettingsError", "SettingsTypeError", "UnknownNameError",
    "ResourceError", "InputFileError", "ClusterError", "BlockError",
    "EventsIgnoredWarning", "ProtocolError",
]


class MasndoError(Exception):
    """Base class of every masndo exception.

    What to do: catch it to handle any error masndo raises; the message
    says what was wrong and where."""


class _ProblemsError(MasndoError):
    """An error carrying a list of problems, one message line each."""

    def __init__(self, problems, header=None):
        if isinstance(problems, str):
            problems = [problems]
        self.problems = list(problems)
        lines = ([header] if header else []) + [
            p if len(self.problems) == 1 and not header else f"  - {p}"
            for p in self.problems]
        super().__init__("\n".join(lines))


class ModelError(_ProblemsError, ValueError):
    """An agent model that is not a strict-feedback MIMO model.

    What to do: check the model's n, m, s and the shapes of its F^q and
    G^q (G^q invertible for q < n, G^n of full row rank); ``masndo models``
    lists the shipped ones."""


class ProtocolError(_ProblemsError, ValueError):
    """A protocol definition that cannot be used (`masndo.protocols`).

    What to do: fix the definition the message names (a block's inputs,
    a gain's shape or rule); the guide's page on defining protocols shows
    each method."""


class GraphError(_ProblemsError, ValueError):
    """A communication graph or pinning vector that cannot be used.

    What to do: make every agent reachable from a pinned agent, the
    weights non-negative (symmetric for an undirected graph) and the
    pinning vector one entry per agent."""


class DimensionError(_ProblemsError, ValueError):
    """Arrays of the wrong shape (initial states, gains, disturbances).

    What to do: give each array the shape the message states (x0: n m
    values; C: n gains; one disturbance per level and channel)."""


class BlockError(_ProblemsError, ValueError):
    """Blocks that cannot be wired into a loop: a signal published by two
    blocks, an input that reads a signal no block publishes, a signal name
    not of the form ``name[i]``.

    What to do: rename or remove the block the message names so every
    signal has one publisher and every input a source."""


class ScenarioError(_ProblemsError, ValueError):
    """A scenario file that is not valid; ``problems`` lists each key.

    What to do: fix each key listed (the scenario-file page gives every
    key's type, default and rule), then run ``masndo check`` on it."""


class SettingsError(_ProblemsError, ValueError):
    """A keyword argument or command-line option with a bad value (a
    solver method, a step, a list of times, a number of workers).

    What to do: pass a value the message allows; it lists them."""


class SettingsTypeError(_ProblemsError, TypeError):
    """A keyword argument of the wrong type (e.g. a plant that is neither
    an FMU path nor a plant specification).

    What to do: pass the type the message names."""


class UnknownNameError(_ProblemsError, KeyError):
    """A name that does not exist: an agent, a block, an output signal, a
    model.  Its message prints as written (not quoted as `KeyError`'s).

    What to do: use one of the names the message lists."""

    def __str__(self):
        return Exception.__str__(self)


class ResourceError(MasndoError, MemoryError):
    """A problem too large to build or run here (e.g. a closed loop whose
    interconnection would not fit in memory), refused from its sizes.

    What to do: use the fused path (``engine = "fused"``), which holds a
    large network in a few vectors, or a smaller network."""


class InputFileError(MasndoError, OSError):
    """A file or folder the user named that cannot be read or written
    (missing, a folder where a file is expected, no permission).

    ``path`` is the file or folder, ``reason`` the operating system's
    reason (e.g. ``'No such file or directory'``).

    What to do: check the path and its permissions.
    """

    def __init__(self, message, path=None, reason=None):
        self.path, self.reason = path, reason
        super().__init__(message)

    def __str__(self):
        return Exception.__str__(self)


class ClusterError(MasndoError, RuntimeError):
    """A Dask cluster that cannot run the jobs: no scheduler answers, it
    has no worker, or its workers do not run this masndo.

    What to do: check the scheduler's address (``--scheduler``), start
    workers, and install the same masndo on them; or run without
    ``--scheduler`` on an embedded cluster."""


class SimulationError(MasndoError, RuntimeError):
    """A simulation that failed or blew up; ``time`` is when it happened.

    What to do: check the gains (``masndo check``), a smaller step or
    sample step, a stiff method (``method = "Radau"``) or a larger
    ``max_steps``; the message says which rule stopped the run."""

    def __init__(self, message, time=None):
        self.time = time
        super().__init__(message)


class FMUError(_ProblemsError, ValueError):
    """An FMU that cannot be used here (missing, not an FMU, wrong FMI
    version or kind, no binary for this platform, variables that do not
    match an agent).

    What to do: export the FMU for this platform with both interfaces
    (``masndo export-fmu``), or match its variable names to the agent's
    signals as the message lists them."""


class FMICallError(MasndoError, RuntimeError):
    """An FMI call that returned error or fatal.

    Attributes: ``function`` (e.g. ``'fmi2GetDerivatives'``), ``status``
    (its name, e.g. ``'fmi2Error'``), ``time`` (the simulation time of the
    call, or None) and ``log`` (the FMU's log messages, a list of str).

    What to do: read the FMU's log in the message; the FMU's own tool
    explains its errors.
    """

    def __init__(self, function, status, time=None, log=(), message=None):
        self.function, self.status, self.time = function, status, time
        self.log = list(log)
        text = message or (f"{function} returned {status}"
                           + (f" at t = {time:.6g} s" if time is not None
                              else ""))
        if self.log:
            text += "; the FMU logged:\n  " + "\n  ".join(self.log[-20:])
        super().__init__(text)


class EventsIgnoredWarning(UserWarning):
    """A block with events evaluated by a driver that does not handle them
    (python-control's own `input_output_response`): its events are not
    handled (`masndo.events`).  Use `masndo.simulate` or
    `masndo.hybrid_response`.

    What to do: simulate with `masndo.simulate`, which handles the
    events."""
