"""What a friction law gives the locomotion solvers: the protocol every law implements.

`Locomotion` (locomotion.py) owns what every law shares: the shape-space fields along gait
legs, the friction-switch search, the Gauss-Legendre quadrature on smooth pieces, the ODE
solve of one piece (RODAS4 compiled; LSODA, then Radau where it stops) and the cycle loop of
the dynamic model. A law supplies the physics on top:

* the quasi-static limit: the foot displacement over each leg with inertia neglected (the
  line integral -int K dDelta-lambda, with the law's quasi-static ratio K);
* the dynamic model's plan: the gait as steps (an impulse, or none) and smooth pieces, each
  piece advancing the state (X_com, Omega) with the law's compiled right-hand side, and the
  error and notes of the whole solve;
* the first-order inertia estimate and time constant the auto solver decides by;
* the units its coefficients are read in and the sentences the reports print.

A new law is one module here (plus its kernel in model/kernels/), one entry in
`friction.LAWS` and its name in params.FRICTION_LAWS (which validates the TOML without loading
the compiled kernels; a test keeps the two equal); nothing else branches on the law's name.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, NamedTuple, Protocol

import numpy as np

from ...errors import InchwormError

if TYPE_CHECKING:
    from ..gait import Gait, Leg
    from ..locomotion import Locomotion



def solver_name(integrator: str) -> str:
    """How a dynamic result's note names its solver (Locomotion's integrator)."""
    return ("RODAS4 (LSODA/Radau where it stops)" if integrator == "rodas4" else
            "LSODA (Radau where it stalls)")


class DynamicsError(InchwormError, RuntimeError):
    """The body-frame dynamics could not be integrated to the requested tolerance."""


class Step(NamedTuple):
    """An instantaneous leg of the gait (an SMA switched off at once): the CoM stays put, the
    shape jumps to a1 and, where the law's force is unbounded in the limit, the momentum jumps
    by `impulse` (g cm/s; None: no impulse), the error of which moves X by `error_cm`."""

    t1_s: float
    a1: tuple[float, float]
    impulse: float | None = None
    error_cm: float = 0.0


#: one smooth piece of the dynamic model: (X_com, Omega, the cycle's time offset) -> the
#: piece's times after its start (s, the offset included), the foot positions there (cm) and
#: the state (X_com, Omega) at its end
Piece = Callable[[float, float, float], tuple[np.ndarray, np.ndarray, tuple[float, float]]]


class Dynamics(Protocol):
    """One dynamic solve's plan, as a law prepares it for Locomotion.dynamic."""

    #: one cycle (or the whole of a non-periodic gait) in order
    pieces: list[Step | Piece]
    #: what the caller asked for that the law could not honour (a tolerance raised, ...)
    warnings: list[str]

    def error_cm(self, err_cm: float, path_cm: float, cycles: int, span_s: float) -> float:
        """The solve's error estimate from `err_cm` (the surrogate's and the steps') and the
        distance the foot travelled."""
        ...

    def note(self) -> str:
        """How the solver ran (mass, tolerance, regularisation)."""
        ...


class FrictionLaw(Protocol):
    """A friction law between the robot's contact and the ground."""

    @property
    def name(self) -> str:
        """The name RobotParams.friction_law gives it."""
        ...

    @property
    def units(self) -> str:
        """The units its friction coefficients are read in."""
        ...

    @property
    def dynamic_cost_note(self) -> str | None:
        """Said before the dynamic model runs when it is slow, else None."""
        ...

    @property
    def dynamic_accuracy_note(self) -> str:
        """Added where the dynamic model's error exceeds the tolerance asked for ("" if
        nothing)."""
        ...

    def quasi_static_legs(self, loc: Locomotion, legs: list[Leg]
                          ) -> list[tuple[float, float]]:
        """Foot displacement over each leg with inertia neglected (cm), and its error."""
        ...

    def quasi_static_ratio(self, loc: Locomotion, a_left: np.ndarray, a_right: np.ndarray
                           ) -> tuple[np.ndarray, np.ndarray]:
        """At each shape: the quasi-static ratio K (the foot moves xi = -K dDelta-lambda/dt,
        so the local connection is -K grad Delta-lambda) and an integer that changes exactly
        where K stops being smooth (model/geometry.py)."""
        ...

    def leg_switches(self, loc: Locomotion, legs: list[Leg]) -> list[np.ndarray]:
        """Leg fractions (sorted, in (0, 1)) where K stops being smooth along each leg."""
        ...

    def dynamics(self, loc: Locomotion, gait: Gait, rtol: float, mass_g: float,
                 cheb_nodes: int, samples_per_piece: int) -> Dynamics:
        """The dynamic model's plan for one pass of `gait`."""
        ...

    def inertia_estimate(self, loc: Locomotion, gait: Gait) -> float:
        """First-order estimate of |dynamic - quasi-static| per cycle (cm); inf where the
        quasi-static model cannot represent the gait (a step)."""
        ...

    def time_constant(self, loc: Locomotion, gait: Gait) -> tuple[float, str]:
        """The time over which inertia acts (s), and the phrase that states it."""
        ...

    def describe_inertia(self, mass_g: float, time_constant_s: float) -> str:
        """The mass and time constant as the simulate report prints them."""
        ...
