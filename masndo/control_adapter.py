"""Every use of python-control's private API, in one place.

masndo evaluates python-control systems faster and more exactly than their
public methods allow, through these internals of python-control (the range
pinned in ``pyproject.toml``, `TESTED`; ``tests/test_control_adapter.py``
checks each on the installed version and names this module when one has
changed):

``NonlinearIOSystem._rhs(t, x, u)`` and ``_out(t, x, u)``
    A block's state derivative (or next state) and output with its current
    parameters, `x` and `u` passed through as given: no reshaping, no
    conversion to float (so a complex step reaches the block's own code)
    and no parameter update, unlike the public ``dynamics`` and ``output``.
    Used by `update` and `output`.
A subclass of ``NonlinearIOSystem`` that defines ``_rhs`` and ``_out``
    python-control calls them for every evaluation, so a block that keeps
    its own cache (the FMU plant) puts its methods there, through
    `evaluates_itself`, and skips the parameter handling of ``updfcn``.
``InputOutputSystem._name_or_default(name, prefix_suffix_name=None)``
    The name python-control gives a copy (``<name>$copy``, or a new
    ``sys[k]``), used by the FMU blocks' ``copy`` so that their copies are
    named as python-control's are.  Used by `copy_name`.
``InterconnectedSystem._compute_static_io(t, x, u)``
    ``(ulist, ylist)``: every block's inputs, and its outputs followed by
    its inputs, from python-control's own Jacobi sweeps.  Used by
    `static_io`.
``input_output_response`` evaluating ``sys._rhs`` and ``sys._out``
    The continuous-time response calls ``sys._rhs(t, x, u(t))`` for the
    solver and ``sys._out`` at the output times, looked up on the system
    it is given, so an instance attribute of that name replaces the
    class's method for one run.  Used by `evaluated_by`.
``InterconnectedSystem.syslist, connect_map, input_map, output_map,
state_offset, input_offset, output_offset``
    The blocks and the interconnection matrices (``u_i = connect_map y_i +
    input_map w``, ``y = output_map [y_i; u_i]``), read where the loop is
    evaluated in one pass or linearised from its blocks.

Facts masndo keeps about a block (how it is linearised, whether its
complex step was checked) are kept here too, in a table keyed weakly by the
block (`facts`, `fact`), instead of as attributes set on python-control's
objects.
"""

import contextlib
import weakref

__all__ = ["TESTED", "update", "output", "static_io", "evaluated_by",
           "evaluates_itself", "copy_name", "current_params", "update_params",
           "class_functions", "facts", "fact", "INTERCONNECT_ATTRIBUTES"]

#: The python-control versions masndo is tested with (``pyproject.toml``).
TESTED = ">=0.10.2,<0.11"

#: The attributes of `control.InterconnectedSystem` masndo reads.
INTERCONNECT_ATTRIBUTES = ("syslist", "connect_map", "input_map",
                           "output_map", "state_offset", "input_offset",
                           "output_offset")


def update(sys, t, x, u):
    """The state derivative (continuous) or next state (discrete) of block
    `sys` at ``(t, x, u)``, `x` and `u` passed through unchanged
    (``sys._rhs``)."""
    return sys._rhs(t, x, u)


def output(sys, t, x, u):
    """The output of block `sys` at ``(t, x, u)``, `x` and `u` passed
    through unchanged (``sys._out``)."""
    return sys._out(t, x, u)


def current_params(sys):
    """The parameter values block `sys` evaluates with now: python-control's
    ``sys._current_params`` (its ``params`` defaults updated with a run's
    dict by ``_update_params``), or its defaults before any run."""
    cur = getattr(sys, "_current_params", None)
    return sys.params if cur is None else cur


def update_params(system, params):
    """Set the parameter values `system` (a block or an interconnect, whose
    blocks get the merged dict) evaluates with: its defaults updated with
    `params` (``system._update_params``)."""
    system._update_params(params)


def static_io(system, t, x, u):
    """``(ulist, ylist)`` of an interconnected `system` at ``(t, x, u)`` by
    python-control's own sweeps (``system._compute_static_io``)."""
    return system._compute_static_io(t, x, u)


def evaluates_itself(update, output):
    """A class decorator for a `control.NonlinearIOSystem` subclass whose
    methods named `update` and `output` (``f(self, t, x, u) -> array``)
    are what python-control calls for its right-hand side (or next state)
    and its output, in place of ``updfcn``/``outfcn`` with parameters."""
    def decorate(cls):
        cls._rhs = getattr(cls, update)
        cls._out = getattr(cls, output)
        return cls
    return decorate


def copy_name(sys, name=None, use_prefix_suffix=True):
    """The name `control.InputOutputSystem.copy` would give a copy of
    `sys`: `name` if given, else ``sys.name`` with python-control's copy
    prefix and suffix (`use_prefix_suffix`), else a new generic name."""
    if name is not None:
        return name
    if use_prefix_suffix:
        return sys._name_or_default(sys.name, prefix_suffix_name="duplicate")
    return sys._name_or_default(None)


def class_functions(sys):
    """``(update, output)`` of `sys` as its class defines them (bound to
    `sys`), whatever `evaluated_by` has put in their place."""
    cls = type(sys)
    return cls._rhs.__get__(sys, cls), cls._out.__get__(sys, cls)


@contextlib.contextmanager
def evaluated_by(system, update, output):
    """For the length of the ``with`` block, `control.input_output_response`
    of `system` evaluates ``update(t, x, u)`` and ``output(t, x, u)`` in
    place of the system's own right-hand side and output; the system's own
    are put back afterwards, also when the block raises.

    Parameters
    ----------
    system : control.NonlinearIOSystem
    update, output : callable
        ``f(t, x, u) -> array``, the values python-control's would give.
    """
    own = {k: vars(system)[k] for k in ("_rhs", "_out")
           if k in vars(system)}            # an enclosing evaluated_by's
    system._rhs, system._out = update, output
    try:
        yield system
    finally:
        del system._rhs, system._out        # back to the class's methods
        for k, v in own.items():
            setattr(system, k, v)


# -- per-block facts --------------------------------------------------------

#: per python-control block, what masndo has learnt of it (`facts`)
_FACTS: "weakref.WeakKeyDictionary[object, dict]" = \
    weakref.WeakKeyDictionary()


def facts(sys):
    """The mutable dict of what masndo knows of block `sys` (kept while the
    block lives; nothing is set on the block)."""
    try:
        return _FACTS[sys]
    except KeyError:
        return _FACTS.setdefault(sys, {})


def fact(sys, key, default=None, inherited=False):
    """One fact of block `sys`: from `facts`, else the block's own
    attribute of that name (masndo's block classes declare some, e.g. an
    FMU block's ``direct_feedthrough``), else, if `inherited` and the
    block wraps another (a ``continuous`` attribute, as
    `masndo.blocks.discretize.SampledBlock`), that block's; `default` if
    none has it.  Only facts that hold for the wrapper too (which inputs
    pass straight through, whether the code takes complex arguments) are
    looked up `inherited`."""
    seen = set()
    while sys is not None and id(sys) not in seen:
        seen.add(id(sys))
        try:
            known = _FACTS.get(sys)
        except TypeError:                   # not weakly referenceable
            known = None
        if known is not None and key in known:
            return known[key]
        value = getattr(sys, key, None)
        if value is not None:
            return value
        sys = getattr(sys, "continuous", None) if inherited else None
    return default
