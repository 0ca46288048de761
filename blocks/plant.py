"""The plant block: an agent's strict-feedback model as a NonlinearIOSystem.

Inputs ``u[k]`` (k < s) and the external disturbances ``d1[l] .. dn[l]``;
states ``x1[l] .. xn[l]``; outputs every state ``xq[l]`` and the compound
disturbance ``Dq[l] = DeltaF^q(xbar^q) + d^q`` (for observer assessment).

A model with events (``model.has_events``: ``sign``, ``Abs``, ``Min``,
``Max`` or ``Piecewise`` in its ``DeltaF``) gives an `EventPlant`: the same
signals, right-hand side and outputs smooth given its modes (the hybrid
form of `masndo.models.events`), and the event protocol of
`masndo.events`, so that the hybrid drivers locate every switching.
"""

from __future__ import annotations

import copy as _copy
import math
import warnings
from collections.abc import Mapping
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt
import control as ct

from masndo import control_adapter as _ct
from masndo.blocks.jacobian import set_jacobian
from masndo.blocks.signals import vec
from masndo.errors import EventsIgnoredWarning, SettingsTypeError
from masndo.models.events import reported_indicators, switched_modes

if TYPE_CHECKING:
    from masndo.models.base import StrictFeedbackModel

__all__ = ["plant_block", "EventPlant"]


def plant_block(model: StrictFeedbackModel, name: str = "plant",
                params: Mapping[str, float] | None = None,
                x0: npt.ArrayLike | None = None, agent: str | None = None
                ) -> ct.NonlinearIOSystem:
    """The plant of `model` (a `StrictFeedbackModel`) at parameter values
    ``params`` (defaults otherwise).

    Inputs ``u[k]`` and the external disturbances ``d1[l] .. dn[l]``;
    states ``x1[l] .. xn[l]``; outputs every state and the compound
    disturbances ``D1[l] .. Dn[l]`` (module docstring).  Its exact
    Jacobian comes from the model's SymPy definition.

    Parameters
    ----------
    model : StrictFeedbackModel
        The agent's model.
    name : str
        The system's name.
    params : mapping of str to float, optional
        Values of some of the model's parameters (the defaults
        otherwise).
    x0 : array_like, optional
        The plant's initial state, (n*m,), from which a model with events
        sets its modes (zeros if None); not used by a model without events.
    agent : str, optional
        The agent's name: the block then takes python-control ``params``,
        its defaults ``<agent>_<name>`` for every model parameter; a run's
        value is the bare name (``c``) if given, else the prefixed one
        (``A1_c``).

    Returns
    -------
    control.NonlinearIOSystem
        An `EventPlant` if ``model.has_events``.

    Raises
    ------
    masndo.errors.ModelError
        If `params` names a parameter the model does not have or a value
        is not finite (`StrictFeedbackModel.parameter_values`).

    Examples
    --------
    >>> import numpy as np
    >>> from masndo.blocks import plant_block
    >>> from masndo.models import get_model
    >>> plant = plant_block(get_model("paper"))
    >>> plant.input_labels
    ['u[0]', 'u[1]', 'd1[0]', 'd1[1]', 'd2[0]', 'd2[1]']
    >>> plant.output_labels
    ['x1[0]', 'x1[1]', 'x2[0]', 'x2[1]', 'D1[0]', 'D1[1]', 'D2[0]', 'D2[1]']
    >>> x = np.array([0.5, 1.0, 0.2, 0.3])
    >>> print(np.round(plant.dynamics(0.0, x, np.zeros(6)), 4))
    [0.4397 1.3    0.008  0.0523]

    With an agent's name, the model's parameters are python-control
    parameters of the block:

    >>> a1 = plant_block(get_model("paper"), params={"c": 0.5}, agent="A1")
    >>> a1.params
    {'A1_c': 0.5}
    >>> print(np.round(a1.dynamics(0.0, x, np.zeros(6), {"c": 0.1}), 4))
    [0.4397 1.3    0.008  0.0523]

    A model with events gives an `EventPlant`:

    >>> stop = plant_block(get_model("hard_stop"), x0=[0.6, 0.0])
    >>> type(stop).__name__, stop.modes
    ('EventPlant', array([ 1., -1.]))
    """
    if model.has_events:
        return EventPlant(model, name, params, x0, agent=agent)
    cm = model.compile(params)
    s = model.s
    resolve = _ParamsResolver(model, agent, cm)

    def updfcn(t, x, u, params):
        return resolve(params).rhs(x, u[:s], u[s:])

    def outfcn(t, x, u, params):
        return _plant_outputs(resolve(params), x, u)

    def jacobian(t, x, u):
        """Exact, from the model's SymPy definition, at the block's
        current parameter values
        (`masndo.control_adapter.current_params`)."""
        return _plant_jacobian(resolve(_ct.current_params(sys)), x, u)

    states, inputs, outputs = _plant_signals(model.n, model.m, s)
    defaults = {} if agent is None else {
        f"{agent}_{k}": v for k, v in cm.params.items()}
    sys = ct.nlsys(updfcn, outfcn, inputs=inputs, outputs=outputs,
                   states=states, name=name, params=defaults)
    sys.direct_feedthrough = _feedthrough(inputs)
    return set_jacobian(sys, jacobian)


class _ModelOnly:
    """The part of an `AgentDefinition` that
    `masndo.protocols.params.agent_values` reads for a plant: the model,
    and no gains."""

    def __init__(self, model):
        self.model = model

    @staticmethod
    def gains():
        return {}


class _ParamsResolver:
    """The `CompiledModel` for a python-control params dict, its values by
    the one rule of `masndo.protocols.params.agent_values` (the bare name,
    else ``<agent>_<name>``, else the block's value), cached per dict
    object."""

    def __init__(self, model, agent, cm):
        self.model, self.agent, self.cm = model, agent, cm
        self._dict, self._cm = None, cm
        self._definition = _ModelOnly(model)

    def __call__(self, params):
        if params is self._dict:
            return self._cm
        cm = self.cm
        if params and self.agent is not None:
            from masndo.protocols.params import agent_values
            values = agent_values(self._definition, self.agent,
                                  dict(cm.params), params,
                                  names=list(cm.params))
            if any(values[k] != cm.params[k] for k in cm.params):
                cm = self.model.compile(values)
        self._dict, self._cm = params, cm
        return cm


def _plant_signals(n, m, s):
    """``(states, inputs, outputs)``: the plant's signal names (module
    docstring)."""
    states = [v for q in range(1, n + 1) for v in vec(f"x{q}", m)]
    inputs = vec("u", s) + [v for q in range(1, n + 1)
                            for v in vec(f"d{q}", m)]
    outputs = states + [v for q in range(1, n + 1) for v in vec(f"D{q}", m)]
    return states, inputs, outputs


def _feedthrough(inputs):
    """The inputs that reach the outputs directly: the disturbances."""
    return tuple(v for v in inputs if v.startswith("d"))


def _plant_outputs(cm, x, u, modes=None):
    """The plant's outputs ``(x, D)`` with ``D^q = DeltaF^q + d^q``, for
    compiled model `cm` (at `modes` for a model with events)."""
    m = cm.m
    D = np.concatenate([cm.DeltaF(q, x[:q * m], modes)
                        for q in range(1, cm.n + 1)])
    return np.concatenate([x, D + u[cm.s:]])


def _plant_jacobian(cm, x, u, modes=None):
    """``(A, B, C, D)`` of the plant at ``(x, u)``, exact from the model's
    SymPy definition (at fixed `modes` for a model with events)."""
    s, nx = cm.s, cm.n * cm.m
    fx, fu = cm.jacobians(x, u[:s], modes)
    B = np.hstack([fu, np.eye(nx)])                  # df/dd = I
    C = np.vstack([np.eye(nx), cm.DeltaF_jacobian(x, modes)])
    D = np.zeros((2 * nx, s + nx))
    D[nx:, s:] = np.eye(nx)                          # D^q = ... + d^q
    return fx, B, C, D


@_ct.evaluates_itself("_update", "_output")
class EventPlant(ct.NonlinearIOSystem):
    """The plant of a model with events: an event source of `masndo.events`.

    Between events it is the model's hybrid form at its current ``modes``
    (one per event indicator, ``mu_k = sign(z_k)``): the right-hand side,
    the outputs and the exact Jacobian (``jacobian``, as the plant block of
    a smooth model has, taken at the current modes) are smooth.  The
    indicators ``z_k(x)`` are the model's (`n_event_indicators`), reported
    with hysteresis (`masndo.models.events.reported_indicators`); the block
    has no time events, no step events and no discrete inputs, and an
    event sets ``modes = sign(z(x))`` at the state the driver restarts from
    (`update_discrete`, `set_modes_from`).

    Parameters
    ----------
    model : StrictFeedbackModel
        A model with ``has_events``.
    name : str
        The system's name.
    params : mapping of str to float, optional
        Parameter values (defaults otherwise).
    x0 : array_like, optional
        The initial state the modes are set from (zeros if None).
    agent : str, optional
        The agent's name, as for `plant_block`.

    Attributes
    ----------
    modes : ndarray
        The current modes, (n_event_indicators,); a `copy` keeps them.

    Raises
    ------
    masndo.errors.SettingsTypeError
        If `model` has no events (`plant_block` gives its plant).
    masndo.errors.ModelError
        If `params` is refused (as by `plant_block`).

    Warns
    -----
    masndo.errors.EventsIgnoredWarning
        Once per block (a copy warns anew), when the block is evaluated
        while no event-aware driver drives it (between `begin_events` and
        `end_events`) at a state whose modes are not its own: an indicator
        has passed its switching surface (by more than its hysteresis) and
        no one handled the event (python-control's own
        ``input_output_response``, which knows no events, integrates on
        with the old modes).  Where the modes are the state's the results
        are right and nothing is said.

    Notes
    -----
    Run it through `masndo.simulate` (or
    `masndo.loop.hybrid.hybrid_response`, or a sampled loop).  Evaluating
    it undriven is right where its modes are those of the state:
    `masndo.analysis.linearize.linearize_along` sets them
    (`set_modes_from`) at every time it linearises at.
    """

    has_events = True
    switches = True
    discrete_inputs = ()
    jacobian_method = "exact"

    def __init__(self, model: StrictFeedbackModel, name: str = "plant",
                 params: Mapping[str, float] | None = None,
                 x0: npt.ArrayLike | None = None,
                 agent: str | None = None) -> None:
        cm = model.compile(params)
        if not cm.has_events:
            raise SettingsTypeError(
                f"EventPlant {name!r}: model {model.name!r} has no events "
                f"(no sign, Abs, Min, Max or Piecewise in its DeltaF), so "
                f"it has no event plant; build its plant with "
                f"masndo.blocks.plant_block, which gives an EventPlant only "
                f"for a model with events")
        self._model, self._cm = model, cm
        self._resolve = _ParamsResolver(model, agent, cm)
        n, m, s = cm.n, cm.m, cm.s          # the model's, as ints
        self._s, self._nx = s, n * m
        states, inputs, outputs = _plant_signals(n, m, s)
        defaults = {} if agent is None else {
            f"{agent}_{k}": v for k, v in cm.params.items()}
        super().__init__(self._updfcn, self._outfcn, inputs=inputs,
                         outputs=outputs, states=states, name=name,
                         params=defaults)
        self.direct_feedthrough = _feedthrough(inputs)
        self._driven, self._warned = False, False
        self.set_modes_from(np.zeros(self._nx) if x0 is None else
                            np.asarray(x0, dtype=float).reshape(self._nx))

    def __deepcopy__(self, memo):
        # the compiled model and its model are shared (immutable), the rest
        # (modes, labels) copied: python-control's `copy` deep-copies.  A
        # copy is a new block no driver drives yet.
        new = object.__new__(type(self))
        memo[id(self)] = new
        for k, v in self.__dict__.items():
            new.__dict__[k] = v if k in ("_cm", "_model", "_resolve") else \
                _copy.deepcopy(v, memo)
        new._driven, new._warned = False, False
        return new

    @property
    def model(self):
        """The `StrictFeedbackModel` of the plant."""
        return self._model

    def _update_params(self, params):
        # python-control's hook at the start of every run: the compiled
        # model at the run's model parameters (``A1_q_max`` ...), used by
        # every function of the block, indicators included
        super()._update_params(params)
        self._cm = self._resolve(self._current_params)

    # -- evaluation (smooth given the modes) -------------------------------

    def _update(self, t, x, u):
        if not self._driven and not self._warned:
            self._check_driven(t, x)
        s = self._s
        return self._cm.rhs(x, u[:s], u[s:], self.modes)

    def _output(self, t, x, u):
        if not self._driven and not self._warned:
            self._check_driven(t, x)
        return _plant_outputs(self._cm, x, u, self.modes)

    def _updfcn(self, t, x, u, params):
        return self._update(t, x, u)

    def _outfcn(self, t, x, u, params):
        return self._output(t, x, u)

    def jacobian(self, t, x, u):
        """``(A, B, C, D)`` at ``(t, x, u)`` and the current modes, exact
        from the model's SymPy definition."""
        return _plant_jacobian(self._cm, x, u, self.modes)

    def _check_driven(self, t, x):
        """Warn (once) if, undriven, the block is evaluated at a state
        past one of its switching surfaces: an event no one handled."""
        z = self._cm.indicators(np.real(np.asarray(x)))
        r = reported_indicators(z, self.modes)
        # each mode holds while its reported indicator keeps the sign it
        # has where the modes were set: r > 0 (mu != 0), r <= 0 (mu == 0)
        passed = np.flatnonzero((self.modes != 0.0) != (r > 0.0))
        if passed.size == 0:
            return
        self._warned = True
        z_of = self._model.hybrid.indicators
        which = ", ".join(f"indicator {k} (z = {z_of[k]})" for k in passed)
        modes = [float(mu) for mu in self.modes]
        warnings.warn(
            f"{self.name}: the plant of model {self._model.name!r} has "
            f"events, but it is evaluated by a driver that does not handle "
            f"them (e.g. control.input_output_response): at t = {t:.9g} s "
            f"its state has crossed the switching surface of {which} and "
            f"its modes stay {modes}, so the result ignores the "
            f"switching from there on; simulate the loop with "
            f"masndo.simulate or masndo.hybrid_response, which locate "
            f"every event", EventsIgnoredWarning, stacklevel=3)

    # -- the event protocol (masndo.events) --------------------------------

    @property
    def n_event_indicators(self):
        """The number of event indicators (the model's)."""
        return self._cm.n_indicators

    @property
    def indicator_sources(self):
        """The SymPy text of the term each indicator came from."""
        return self._model.hybrid.sources

    def begin_events(self, t0, x0):
        """Start a run at ``(t0, x0)``: the modes from `x0` by the mode
        rule, and the block is driven (no `EventsIgnoredWarning`)."""
        self.set_modes_from(x0)
        self._driven = True

    def end_events(self):
        """End a run: the block is no longer driven."""
        self._driven = False

    def event_indicators(self, t, x, u):
        """The model's event indicators ``z(x)`` as reported under the
        current modes, with hysteresis
        (`masndo.models.events.reported_indicators`); they do not depend on
        the time or the inputs."""
        return reported_indicators(
            self._cm.indicators(np.asarray(x, dtype=float)), self.modes)

    def next_event_time(self):
        """No time events: ``math.inf``."""
        return math.inf

    def completed_step(self, t, x, u):
        """No step events: ``(False, False)``."""
        return False, False

    def enter_event_mode(self, t, x, u):
        """Nothing to do: the modes change in `update_discrete`."""

    def update_discrete(self, t, x, u):
        """Switch the modes whose indicator has left its domain at `x`
        (`masndo.models.events.switched_modes`; the others keep theirs);
        one round suffices: ``(False, False)``."""
        self.modes = switched_modes(
            self._cm.indicators(np.asarray(x, dtype=float)), self.modes)
        return False, False

    def leave_event_mode(self, t):
        """The continuous state never jumps: None."""
        return None

    def set_modes_from(self, x):
        """Set the modes from state `x` by the mode rule (``sign(z(x))``,
        as at initialization); returns them."""
        self.modes = self._cm.modes_at(np.asarray(x, dtype=float))
        return self.modes
