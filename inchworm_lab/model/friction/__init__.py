"""Friction laws between the robot's contact and the ground, one module each, behind one
protocol (base.FrictionLaw); `law_for(params)` is the law RobotParams.friction_law names."""

from __future__ import annotations

from ..params import ParameterError, RobotParams
from .base import Dynamics, DynamicsError, FrictionLaw, Piece, Step
from .coulomb import Coulomb
from .viscous import Viscous

#: every law by the name RobotParams.friction_law gives it (the same names, in order)
LAWS: dict[str, FrictionLaw] = {law.name: law for law in (Viscous(), Coulomb())}


def law_named(name: str) -> FrictionLaw:
    """The friction law of that name (a ParameterError, naming the choices, if none)."""
    try:
        return LAWS[name]
    except KeyError:
        raise ParameterError(f"friction_law must be one of {tuple(LAWS)}, got {name!r}"
                             ) from None


def law_for(params: RobotParams) -> FrictionLaw:
    """The friction law `params.friction_law` names."""
    return law_named(params.friction_law)


__all__ = ["LAWS", "Coulomb", "Dynamics", "DynamicsError", "FrictionLaw", "Piece", "Step",
           "Viscous", "law_for", "law_named"]
