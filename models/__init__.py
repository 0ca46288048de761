"""Agent models: strict-feedback MIMO plants, each defined once in SymPy.

`MODELS` maps a model's name to its class; `get_model` returns an instance.
"""

from __future__ import annotations

from typing import TypeVar

from masndo.errors import ModelError
from masndo.models.base import CompiledModel, StrictFeedbackModel
from masndo.models.arm import TwoLinkArmWithMotors
from masndo.models.arm_coulomb import TwoLinkArmCoulomb
from masndo.models.flexible_joint import FlexibleJoints
from masndo.models.hard_stop import JointWithHardStops
from masndo.models.overactuated import ThreeThrusterVehicle
from masndo.models.paper import PaperFollower

__all__ = ["StrictFeedbackModel", "CompiledModel", "MODELS", "get_model",
           "register_model", "PaperFollower", "TwoLinkArmWithMotors",
           "FlexibleJoints", "ThreeThrusterVehicle", "TwoLinkArmCoulomb",
           "JointWithHardStops"]

#: The registered models: name -> `StrictFeedbackModel` subclass.
MODELS: dict[str, type[StrictFeedbackModel]] = {}

_ModelClass = TypeVar("_ModelClass", bound=type[StrictFeedbackModel])


def register_model(cls: _ModelClass) -> _ModelClass:
    """Add a `StrictFeedbackModel` subclass to `MODELS` (usable as a
    decorator); returns the class.

    The class is registered under its ``name``, replacing any class
    registered under that name before.  The class is not instantiated
    (nor checked) here: `get_model` does that.

    Parameters
    ----------
    cls : type
        A subclass of `StrictFeedbackModel`.

    Returns
    -------
    type
        `cls` itself.

    Raises
    ------
    masndo.errors.ModelError
        If `cls` is not a `StrictFeedbackModel` subclass.

    Examples
    --------
    >>> import sympy as sp
    >>> from masndo.models import (
    ...     MODELS, StrictFeedbackModel, get_model, register_model)
    >>> @register_model
    ... class Integrators(StrictFeedbackModel):
    ...     name = "integrators"
    ...     n, m, s = 2, 1, 1
    ...     def equations(self, x, p):
    ...         return [sp.zeros(1, 1)] * 2, [sp.eye(1)] * 2, None
    >>> MODELS["integrators"] is Integrators
    True
    >>> get_model("integrators")
    <Integrators 'integrators': n=2, m=1, s=1>
    >>> del MODELS["integrators"]      # leave the registry as it was
    >>> register_model(int)
    Traceback (most recent call last):
        ...
    masndo.errors.ModelError: register_model expects a ... got <class 'int'>
    """
    if not (isinstance(cls, type) and issubclass(cls, StrictFeedbackModel)):
        raise ModelError(f"register_model expects a StrictFeedbackModel "
                         f"subclass, got {cls!r}")
    MODELS[cls.name] = cls
    return cls


def get_model(name: str | StrictFeedbackModel) -> StrictFeedbackModel:
    """The model registered as ``name`` (an instance), or a ModelError that
    lists the known names.

    One instance per registered class is kept, so that its compiled
    functions are shared.

    Parameters
    ----------
    name : str or StrictFeedbackModel
        A key of `MODELS`; a model instance is returned as it is.

    Returns
    -------
    StrictFeedbackModel
        The instance of the registered class.

    Raises
    ------
    masndo.errors.ModelError
        If `name` is not a registered model's name (the message lists the
        known names), or if the registered class does not validate.

    Examples
    --------
    >>> from masndo.models import get_model
    >>> model = get_model("arm")
    >>> model
    <TwoLinkArmWithMotors 'arm': n=3, m=2, s=2>
    >>> get_model("arm") is model
    True
    >>> get_model("robot")
    Traceback (most recent call last):
        ...
    masndo.errors.ModelError: unknown model 'robot'; known models are ...
    """
    if isinstance(name, StrictFeedbackModel):
        return name
    try:
        cls = MODELS[name]
    except (KeyError, TypeError):
        raise ModelError(f"unknown model {name!r}; known models are "
                         f"{sorted(MODELS)} (see `masndo models`)") from None
    return _instance(cls)


_INSTANCES: dict[type[StrictFeedbackModel], StrictFeedbackModel] = {}


def _instance(cls: type[StrictFeedbackModel]) -> StrictFeedbackModel:
    # One instance per class, so that compiled functions are shared.
    if cls not in _INSTANCES:
        _INSTANCES[cls] = cls()
    return _INSTANCES[cls]


register_model(PaperFollower)
register_model(TwoLinkArmWithMotors)
register_model(FlexibleJoints)
register_model(ThreeThrusterVehicle)
register_model(TwoLinkArmCoulomb)
register_model(JointWithHardStops)
