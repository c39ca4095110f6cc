"""The contact and friction half of identification (issue 20): f_GND, c_min, the μ ratio, the
absolute μ where the dynamics make it observable and the friction law, from the measured A(t)
and the body's pose and both feet over time.

NOT BUILT YET. `identify_contact` says so: its result carries no value, the calibration keeps
the base calibration's contact and friction parameters, and the report says they were not
identified. What it will receive is what the actuator half receives (the sessions on the
board's clock, studies/identify/sessions.py, with the fitted frames' poses to be added there)
and the identified actuator, through the same task map for its multi-starts and profiles.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

from ...model.params import RobotParams
from .sessions import SessionData

#: the parameters this half is to identify (RobotParams fields)
CONTACT_FIELDS = ("f_gnd_cm", "c_min_cm", "mu_high_g_per_cm_s", "mu_low_g_per_cm_s",
                  "friction_law", "coulomb_mu_high", "coulomb_mu_low")
NOT_IDENTIFIED = "not yet identified"


@dataclass(frozen=True)
class ContactResult:
    status: str                         # NOT_IDENTIFIED until this half is built
    reason: str
    #: the values the calibration keeps (the base calibration's), by field
    kept: dict[str, object] = field(default_factory=dict)

    @property
    def identified(self) -> bool:
        return self.status != NOT_IDENTIFIED


def identify_contact(sessions: Sequence[SessionData], robot: RobotParams) -> ContactResult:
    """Contact and friction from the sessions: not built yet (see the module docstring)."""
    return ContactResult(NOT_IDENTIFIED, "contact and friction identification is not built "
                         "yet (issue 20): the base calibration's values are kept",
                         {f: getattr(robot, f) for f in CONTACT_FIELDS})
