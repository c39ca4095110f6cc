"""Robot parameters: one frozen, validated record with units in every field name.

Lengths are in centimetres and masses in grams because the paper states its robot in those
units (sigma_min = 6.636 cm, rho0 = 4.8 g/cm) and its actuation amplitudes A multiply a beta
density whose heights are in cm. Outputs at the CLI boundary are converted to mm.
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
import tomllib
from dataclasses import dataclass, fields
from typing import Any

import tomli_w

from ..errors import InchwormError

FRICTION_RULES = ("contact-length", "tangent-angle")
#: "viscous": the paper's law, force = mu * velocity * contact length (eqs. 13-16);
#: "coulomb": rate-independent, force = mu_c * normal load, the load spread over the contact
FRICTION_LAWS = ("viscous", "coulomb")
#: the coils' response (model/sma.py): "lag", the first-order lag in A (SmaModel); "thermal",
#: a temperature with Newton cooling and a transformation fraction with hysteresis (ThermalSma)
SMA_MODELS = ("lag", "thermal")
#: the thermal model's per-side parameters, each a (left, right) pair
THERMAL_FIELDS = ("sma_thermal_tau_s", "sma_thermal_power", "sma_thermal_heat_start",
                  "sma_thermal_heat_finish", "sma_thermal_cool_start", "sma_thermal_cool_finish")
#: what a robot calibration file must state: the parameters the paper measures (the others
#: have documented defaults, docs/model.md "Unstated parameters")
REQUIRED = ("alpha", "beta", "sigma_min_cm", "length_cm", "rho0_g_per_cm", "a_max_cm",
            "mu_high_g_per_cm_s", "mu_low_g_per_cm_s")


class ParameterError(InchwormError, ValueError):
    """A parameter set that cannot describe a physical robot."""


def thermal_problem(tau_s: float, power: float, heat_start: float, heat_finish: float,
                    cool_start: float, cool_finish: float) -> str | None:
    """What makes one coil's thermal parameters unphysical (model/sma.py, ThermalSma), or
    None: positive time constant and power, 0 <= cool_finish < cool_start, 0 <= heat_start <
    heat_finish, and the cooling branch at or below the heating one in temperature
    (cool_finish <= heat_start, cool_start <= heat_finish), without which the hysteresis
    loop is not a loop."""
    if not (tau_s > 0 and power > 0):
        return f"tau_s and power must be > 0, got {tau_s} and {power}"
    if not 0 <= heat_start < heat_finish:
        return f"need 0 <= heat_start < heat_finish, got {heat_start}, {heat_finish}"
    if not 0 <= cool_finish < cool_start:
        return f"need 0 <= cool_finish < cool_start, got {cool_finish}, {cool_start}"
    if cool_finish > heat_start or cool_start > heat_finish:
        return (f"the cooling window [{cool_finish}, {cool_start}] must lie at or below the "
                f"heating window [{heat_start}, {heat_finish}] (cool_finish <= heat_start, "
                "cool_start <= heat_finish)")
    return None


@dataclass(frozen=True)
class RobotParams:
    """Shape, mass and friction parameters of one SMA inchworm.

    Attributes (units in the names):
        alpha, beta: beta-density exponents of each actuator's bump (both > 1).
        sigma_min_cm: feet distance under maximal actuation of both sides; the support
            length of each bump.
        length_cm: body length L (feet distance with no actuation).
        rho0_g_per_cm: linear mass density along the arclength.
        a_max_cm: maximal actuation amplitude (the paper's a-bar).
        mu_high_g_per_cm_s, mu_low_g_per_cm_s: viscous friction per unit projected contact
            length (force = mu * velocity * length), for the high- and low-friction state.
        f_gnd_cm: height below which a body point counts as touching the ground.
        c_min_cm: minimum foot contact length (the paper's c-bar_min).
        friction_rule: how a foot picks mu_high or mu_low (see docs/model.md):
            "contact-length" (paper sec. IV: a foot whose contact was corrected up to c_min
            slides on its low-friction element) or "tangent-angle" (paper sec. II: the foot
            tangent angle against the critical DFM angle).
        dfm_critical_angle_deg: psi*, used by the "tangent-angle" rule.
        gain_left, gain_right: the actuation A each side's coil settles at under full duty
            (the SMA response, model/sma.py); A at duty u settles at gain * s(u) / s(1),
            s(u) = 1 - exp(-u / sma_duty_saturation).
        sma_tau_heat_s, sma_tau_cool_s: the coils' first-order time constants while A rises
            (heating) and falls (cooling): the paper's shape trails its stepped current
            (Sec. V-B, Fig. 8) because the alloy cools slowly.
        sma_duty_saturation: the duty scale of the settled A's saturation.
        friction_law: "viscous" (the paper's) or "coulomb" (rate-independent; see
            docs/model.md): each contact point resists sliding with coulomb_mu times its
            share of the weight, the weight spread evenly over the contact length.
        coulomb_mu_high, coulomb_mu_low: the Coulomb friction coefficients (dimensionless)
            of the high- and low-friction state (the same friction rule picks them).
        sma_model: which response the coils follow: "lag" (the first-order lag above, the
            default) or "thermal" (the sma_thermal_* parameters and each side's gain;
            `inchworm-lab identify` fits both and chooses).
        sma_thermal_*: the thermal model with hysteresis (model/sma.py, ThermalSma), each a
            (left, right) pair: tau_s the coil's thermal time constant (Newton cooling);
            power p, heating proportional to duty^p (1: Joule heating at a constant
            resistance); heat_start, heat_finish the transformation window on heating and
            cool_start, cool_finish the one on cooling (the literature's A_s, A_f, M_s, M_f),
            in units of the temperature rise full duty settles at (0 ambient, 1 full duty);
            cool_finish <= heat_start, cool_start <= heat_finish (the cooling branch lies
            below the heating one in temperature: hysteresis). A = gain * fraction; duties
            below heat_start^(1/p) give no actuation from cold (the dead zone).
    """

    alpha: float = 2.0
    beta: float = 2.3
    sigma_min_cm: float = 6.636
    length_cm: float = 8.9
    rho0_g_per_cm: float = 4.8
    a_max_cm: float = 0.75
    mu_high_g_per_cm_s: float = 40.0
    mu_low_g_per_cm_s: float = 10.0
    f_gnd_cm: float = 0.05
    c_min_cm: float = 0.2
    friction_rule: str = "contact-length"
    dfm_critical_angle_deg: float = 53.13010235415598
    gain_left: float = 0.75
    gain_right: float = 0.75
    sma_tau_heat_s: float = 0.35
    sma_tau_cool_s: float = 1.2
    sma_duty_saturation: float = 0.5
    friction_law: str = "viscous"
    coulomb_mu_high: float = 0.8
    coulomb_mu_low: float = 0.2
    #: the markers' diameter (mm): with the camera's plane mapping it sets the blob sizes a
    #: tracker accepts
    marker_diameter_mm: float = 2.0
    #: the markers' arclength positions along the body, 0 at the left foot, 1 at the right;
    #: empty: seven equally spaced from foot to foot
    marker_fractions: tuple[float, ...] = ()
    sma_model: str = "lag"
    sma_thermal_tau_s: tuple[float, float] = (0.8, 0.8)
    sma_thermal_power: tuple[float, float] = (1.0, 1.0)
    sma_thermal_heat_start: tuple[float, float] = (0.15, 0.15)
    sma_thermal_heat_finish: tuple[float, float] = (0.6, 0.6)
    sma_thermal_cool_start: tuple[float, float] = (0.45, 0.45)
    sma_thermal_cool_finish: tuple[float, float] = (0.05, 0.05)

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if f.type in ("float", float):
                if isinstance(v, bool) or not isinstance(v, (int, float)):
                    raise ParameterError(f"{f.name} must be a number, got {v!r}")
                if not math.isfinite(v):
                    raise ParameterError(f"{f.name} must be finite, got {v!r}")
                object.__setattr__(self, f.name, float(v))
        if self.alpha <= 1.0 or self.beta <= 1.0:
            raise ParameterError(
                f"alpha and beta must both be > 1 (got alpha={self.alpha}, beta={self.beta}): "
                "with an exponent <= 1 the beta bump does not return to the ground at its end "
                "and its arclength is infinite or undefined"
            )
        if self.sigma_min_cm <= 0:
            raise ParameterError(f"sigma_min_cm must be > 0, got {self.sigma_min_cm}")
        if not self.sigma_min_cm < self.length_cm:
            raise ParameterError(
                f"length_cm ({self.length_cm}) must exceed sigma_min_cm ({self.sigma_min_cm})"
            )
        for name in ("rho0_g_per_cm", "a_max_cm", "mu_high_g_per_cm_s", "mu_low_g_per_cm_s",
                     "gain_left", "gain_right", "sma_tau_heat_s", "sma_tau_cool_s",
                     "sma_duty_saturation", "coulomb_mu_high", "coulomb_mu_low",
                     "marker_diameter_mm"):
            if getattr(self, name) <= 0:
                raise ParameterError(f"{name} must be > 0, got {getattr(self, name)}")
        if self.mu_low_g_per_cm_s > self.mu_high_g_per_cm_s:
            raise ParameterError(
                f"mu_low_g_per_cm_s ({self.mu_low_g_per_cm_s}) exceeds mu_high_g_per_cm_s "
                f"({self.mu_high_g_per_cm_s})"
            )
        if self.coulomb_mu_low > self.coulomb_mu_high:
            raise ParameterError(f"coulomb_mu_low ({self.coulomb_mu_low}) exceeds "
                                 f"coulomb_mu_high ({self.coulomb_mu_high})")
        if self.f_gnd_cm < 0 or self.c_min_cm < 0:
            raise ParameterError("f_gnd_cm and c_min_cm must be >= 0")
        if self.f_gnd_cm == 0 and self.c_min_cm == 0:
            raise ParameterError(
                "f_gnd_cm = 0 and c_min_cm = 0 give the feet zero contact length, so no "
                "friction holds the robot: set c_min_cm > 0 (the feet's minimum contact) or "
                "f_gnd_cm > 0")
        if self.friction_law not in FRICTION_LAWS:
            raise ParameterError(
                f"friction_law must be one of {FRICTION_LAWS}, got {self.friction_law!r}")
        if self.c_min_cm >= 0.5 * (self.length_cm - self.sigma_min_cm) + self.sigma_min_cm / 2:
            raise ParameterError(f"c_min_cm ({self.c_min_cm}) is longer than half the body")
        if self.friction_rule not in FRICTION_RULES:
            raise ParameterError(
                f"friction_rule must be one of {FRICTION_RULES}, got {self.friction_rule!r}"
            )
        fr = tuple(self.marker_fractions)
        if not all(isinstance(v, (int, float)) and not isinstance(v, bool) and
                   math.isfinite(v) and 0.0 <= v <= 1.0 for v in fr) or (fr and (
                len(fr) < 3 or any(b <= a for a, b in zip(fr, fr[1:], strict=False)))):
            raise ParameterError("marker_fractions must be 3 or more increasing numbers in "
                                 f"[0, 1] (or empty), got {list(fr)}")
        object.__setattr__(self, "marker_fractions", tuple(float(v) for v in fr))
        if not 0.0 < self.dfm_critical_angle_deg < 90.0:
            raise ParameterError("dfm_critical_angle_deg must lie in (0, 90)")
        if self.sma_model not in SMA_MODELS:
            raise ParameterError(f"sma_model must be one of {SMA_MODELS}, got {self.sma_model!r}")
        for name in THERMAL_FIELDS:
            v = getattr(self, name)
            if isinstance(v, (str, bytes)) or not hasattr(v, "__len__") or len(v) != 2 or not all(
                    isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)
                    for x in v):
                raise ParameterError(f"{name} must be a (left, right) pair of numbers, got {v!r}")
            object.__setattr__(self, name, (float(v[0]), float(v[1])))
        for side, label in ((0, "left"), (1, "right")):
            why = thermal_problem(*(getattr(self, n)[side] for n in THERMAL_FIELDS))
            if why:
                raise ParameterError(f"the {label} coil's thermal model: {why}")

    # -- derived quantities -------------------------------------------------------------
    @property
    def mass_g(self) -> float:
        """Total mass: the arclength constraint fixes it at rho0 * L for every shape."""
        return self.rho0_g_per_cm * self.length_cm

    @property
    def max_stretch_cm(self) -> float:
        """L - sigma_min: the largest possible feet offset Delta-lambda (at A = 0)."""
        return self.length_cm - self.sigma_min_cm

    def replace(self, **changes: Any) -> RobotParams:
        return dataclasses.replace(self, **changes)

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def cache_key(self) -> str:
        """A stable text of the shape-defining fields (friction does not change the shape)."""
        keys = ("alpha", "beta", "sigma_min_cm", "length_cm")
        return json.dumps({k: repr(getattr(self, k)) for k in keys}, sort_keys=True)

    # -- TOML ---------------------------------------------------------------------------
    @classmethod
    def from_toml_text(cls, text: str, path: str = "<text>") -> RobotParams:
        """From a calibration's TOML text (as a session file keeps it); `path` names it in
        error messages."""
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise ParameterError(f"{path} is not valid TOML: {exc}") from None
        table = data.get("robot")
        if not isinstance(table, dict):
            raise ParameterError(f"{path}: no [robot] table (is this a robot calibration? "
                                 "see calibration/paper-robot.toml)")
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(table) - known)
        if unknown:
            raise ParameterError(
                f"{path}: unknown parameter(s) {unknown}; known: {sorted(known)}"
            )
        try:
            params = cls(**table)
        except ParameterError as exc:
            raise ParameterError(f"{path}: {exc}") from None
        missing = [k for k in REQUIRED if k not in table]
        if missing:
            raise ParameterError(f"{path}: missing {', '.join(missing)} (a robot calibration "
                                 "states every parameter the paper measures)")
        return params

    def to_toml_text(self, comment: str = "") -> str:
        """The calibration as TOML text (a [robot] table), `comment` lines at its head; files
        are read and written by `inchworm_lab.store`."""
        head = "".join(f"# {c}\n" for c in comment.splitlines())
        text = tomli_w.dumps({"robot": self.as_dict()})
        # arrays of numbers on one line (tomli_w writes one element a line)
        return head + re.sub(r"\[\n((?:    [^\n\[\]]*,\n)+)\]",
                             lambda m: "[" + ", ".join(v.strip().rstrip(",") for v in
                                                       m.group(1).splitlines()) + "]", text)
