"""The simulated board's SMA coils: what the duty it drives does to each side's actuation A.

Two kinds, chosen on the URL (`sim://?coil=...`, or `scene://?coil=...` for the simulated rig):

* `thermal` (the default): a wire model the project's model (model/sma.py) does not contain,
  so that identifying the actuator from a simulated session is a test and not a tautology.
  Per side, the wire temperature T (K) is heated by the electrical power of the duty and
  cooled to ambient (Newton):

      C dT/dt = u V^2 / R - h (T - T_amb)          (u: duty 0..1 held over each board ms)

  and the alloy's austenite fraction lam in [0, 1] follows T through two transformation
  windows, martensite -> austenite on heating over [A_s, A_f] and back on cooling over
  [M_f, M_s] (M_s < A_f, M_f < A_s: hysteresis). On each window a cosine law (C^1, as
  Liang and Rogers'), F_h(T) = (1 - cos(pi clip((T - A_s)/(A_f - A_s), 0, 1))) / 2 on heating,
  F_c(T) = (1 - cos(pi clip((T - M_f)/(M_s - M_f), 0, 1))) / 2 on cooling, with memory of
  where T last reversed (T_r, lam_r): heating from there runs along the major heating curve
  rescaled to pass through the reversal point,

      lam = lam_r + (1 - lam_r) (F_h(T) - F_h(T_r)) / (1 - F_h(T_r))     (T >= T_r),

  and cooling along the cooling curve through it, lam = lam_r F_c(T) / F_c(T_r) (T <= T_r);
  an interrupted heating is a minor loop. A = gain * lam. A duty whose steady temperature
  T_amb + u V^2 / (R h) stays below A_s never moves the coil (the dead zone, u below
  (A_s - T_amb) R h / V^2), and the wire's heat carries over from cycle to cycle (nothing is
  reset at a cycle's start: T and the reversal point are the coil's state).

  The step is exact for a duty held over the step: T follows the linear ODE's closed form
  T_ss + (T - T_ss) exp(-dt h / C), T is monotone within the step (so a reversal can only
  happen at a step boundary, where it is recorded) and lam is an algebraic function of T and
  the reversal point. The error is float rounding (below 1e-12 K and 1e-12 in lam per step).
  Not modelled: the latent heat of the transformation, the resistance's change with phase and
  temperature, and the stress dependence of the transformation temperatures (each would move
  the twin further from the lag model, none is needed to make it differ).

* `lag`: the model's own first-order lag (model/sma.SmaModel, the calibration's actuator): a
  rig whose actuator is exactly what the model assumes, for checking that an identification
  recognises it.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace
from typing import Protocol

from ..errors import InchwormError
from ..model.params import RobotParams
from ..model.sma import SmaModel

COIL_KINDS = ("thermal", "lag")


class CoilOptionError(InchwormError, ValueError):
    """A coil option on a sim:// or scene:// URL that cannot describe a coil."""


class Coil(Protocol):
    """One side's coil, as the simulated board ticks it."""

    @property
    def a(self) -> float:
        """The actuation A now."""
        ...

    def step(self, duty: float, dt_s: float) -> float:
        """Advance `dt_s` with `duty` (0..1) held; returns the new A."""
        ...


def _window(t_k: float, lo_k: float, hi_k: float) -> float:
    """The cosine transformation law on [lo, hi]: 0 below, 1 above, C^1 in between."""
    x = (t_k - lo_k) / (hi_k - lo_k)
    if x <= 0.0:
        return 0.0
    if x >= 1.0:
        return 1.0
    return 0.5 * (1.0 - math.cos(math.pi * x))


@dataclass
class ThermalCoil:
    """One SMA wire: temperature, austenite fraction with hysteresis, A = gain * fraction
    (the module docstring has the equations). Units in the names; state: t_k, lam, and the
    last reversal (t_rev_k, lam_rev, heating)."""

    gain: float = 0.68
    supply_v: float = 8.0
    resistance_ohm: float = 19.2
    heat_capacity_j_per_k: float = 0.06
    cooling_w_per_k: float = 0.025
    ambient_k: float = 295.0
    a_s_k: float = 335.0
    a_f_k: float = 370.0
    m_s_k: float = 345.0
    m_f_k: float = 315.0

    def __post_init__(self) -> None:
        self.t_k = self.ambient_k       # cold: at ambient, all martensite
        self.lam = 0.0
        self.t_rev_k, self.lam_rev, self.heating = self.t_k, 0.0, False

    @property
    def a(self) -> float:
        return self.gain * self.lam

    @property
    def time_constant_s(self) -> float:
        """C / h: the wire's thermal time constant."""
        return self.heat_capacity_j_per_k / self.cooling_w_per_k

    def power_w(self, duty: float) -> float:
        return duty * self.supply_v ** 2 / self.resistance_ohm

    def steady_k(self, duty: float) -> float:
        """The temperature a held duty settles at."""
        return self.ambient_k + self.power_w(duty) / self.cooling_w_per_k

    @property
    def dead_zone_duty(self) -> float:
        """The duty below which the wire never reaches A_s (the coil never moves)."""
        return (self.a_s_k - self.ambient_k) * self.cooling_w_per_k * self.resistance_ohm / (
            self.supply_v ** 2)

    def fraction_along(self, t_k: float) -> float:
        """The austenite fraction at t_k along the branch the coil is on now (from its last
        reversal, in its present direction)."""
        if self.heating:
            f0 = _window(self.t_rev_k, self.a_s_k, self.a_f_k)
            if f0 >= 1.0:
                return self.lam_rev
            f = _window(max(t_k, self.t_rev_k), self.a_s_k, self.a_f_k)
            return self.lam_rev + (1.0 - self.lam_rev) * (f - f0) / (1.0 - f0)
        f0 = _window(self.t_rev_k, self.m_f_k, self.m_s_k)
        if f0 <= 0.0:
            return self.lam_rev
        f = _window(min(t_k, self.t_rev_k), self.m_f_k, self.m_s_k)
        return self.lam_rev * f / f0

    def step(self, duty: float, dt_s: float) -> float:
        target = self.steady_k(duty)
        t_new = target + (self.t_k - target) * math.exp(-dt_s / self.time_constant_s)
        if t_new != self.t_k:
            heating = t_new > self.t_k
            if heating != self.heating:  # T reversed at the step's start: remember where
                self.t_rev_k, self.lam_rev, self.heating = self.t_k, self.lam, heating
            self.t_k = t_new
            # monotone branches: clipped against rounding at the window's ends
            lam = self.fraction_along(t_new)
            self.lam = min(max(lam, self.lam), 1.0) if heating else max(min(lam, self.lam), 0.0)
        return self.a


#: the thermal coil's parameters, settable on the URL (each side's gain apart)
THERMAL_KEYS = tuple(f.name for f in fields(ThermalCoil) if f.name != "gain")
#: the lag coil's, besides the gains (None: the robot calibration's)
LAG_KEYS = ("tau_heat_s", "tau_cool_s", "duty_saturation")


@dataclass(frozen=True)
class CoilSpec:
    """Both coils of a simulated board, from URL options (`coil`, `gain_left`, `gain_right`,
    the thermal coil's fields, the lag's time constants). The defaults describe a thermal wire
    that differs from the calibration's lag: gains 0.680 and 0.655 (left, right: 4% apart);
    under the default 750 permille gait peak A 0.653 and 0.629 in the first cycle from cold,
    0.658 and 0.634 once warm (the lag's: 0.674 both); the paper's 8 V supply (Sec. V) into
    19.2 ohm, 3.3 W at full duty, a dead zone below 300 permille; a 2.4 s thermal time
    constant; heating window 335-370 K, cooling 345-315 K (about 22 K of hysteresis between
    the windows' midpoints). docs/twin.md gives each value's source.
    For `lag` every value left unset is the robot calibration's (model/sma.SmaModel.of)."""

    coil: str = "thermal"
    gain_left: float | None = None
    gain_right: float | None = None
    # the thermal wire's values: ThermalCoil's defaults, stated once there
    supply_v: float = ThermalCoil.supply_v
    resistance_ohm: float = ThermalCoil.resistance_ohm
    heat_capacity_j_per_k: float = ThermalCoil.heat_capacity_j_per_k
    cooling_w_per_k: float = ThermalCoil.cooling_w_per_k
    ambient_k: float = ThermalCoil.ambient_k
    a_s_k: float = ThermalCoil.a_s_k
    a_f_k: float = ThermalCoil.a_f_k
    m_s_k: float = ThermalCoil.m_s_k
    m_f_k: float = ThermalCoil.m_f_k
    tau_heat_s: float | None = None
    tau_cool_s: float | None = None
    duty_saturation: float | None = None

    #: the thermal coils' default gains (left, right)
    THERMAL_GAINS = (0.680, 0.655)

    def __post_init__(self) -> None:
        if self.coil not in COIL_KINDS:
            raise CoilOptionError(f"coil must be one of {COIL_KINDS}, got {self.coil!r}")
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name == "coil" or v is None:
                continue
            if not (isinstance(v, (int, float)) and math.isfinite(v)):
                raise CoilOptionError(f"coil option {f.name} must be a finite number, got {v!r}")
        pos = ("gain_left", "gain_right", "supply_v", "resistance_ohm", "heat_capacity_j_per_k",
               "cooling_w_per_k", "ambient_k", "tau_heat_s", "tau_cool_s", "duty_saturation")
        bad = [k for k in pos if getattr(self, k) is not None and not getattr(self, k) > 0]
        if bad:
            raise CoilOptionError(f"coil options {', '.join(bad)} must be > 0")
        for k in ("gain_left", "gain_right"):
            v = getattr(self, k)
            if v is not None and v > 1.0:
                raise CoilOptionError(f"{k} = {v}: the actuation A is at most 1 (cm)")
        if self.coil == "thermal":
            if not (self.a_s_k < self.a_f_k and self.m_f_k < self.m_s_k):
                raise CoilOptionError("the transformation windows need a_s_k < a_f_k and "
                                      f"m_f_k < m_s_k (got a_s_k={self.a_s_k}, a_f_k="
                                      f"{self.a_f_k}, m_s_k={self.m_s_k}, m_f_k={self.m_f_k})")
            if not (self.m_f_k < self.a_s_k and self.m_s_k < self.a_f_k):
                raise CoilOptionError("hysteresis needs m_f_k < a_s_k and m_s_k < a_f_k (the "
                                      "cooling window below the heating one)")
            if not self.ambient_k < self.m_f_k:
                raise CoilOptionError(f"ambient_k ({self.ambient_k}) must lie below m_f_k "
                                      f"({self.m_f_k}): a cold coil is all martensite")
            if self.ambient_k + (self.supply_v ** 2 / self.resistance_ohm) / \
                    self.cooling_w_per_k <= self.a_s_k:
                raise CoilOptionError("the coil never reaches a_s_k even at full duty (raise "
                                      "supply_v or lower resistance_ohm, cooling_w_per_k)")

    @classmethod
    def keys(cls) -> tuple[str, ...]:
        return tuple(f.name for f in fields(cls))

    @classmethod
    def from_options(cls, options: dict[str, str], where: str = "") -> CoilSpec:
        """From URL options (strings) named as the fields; others are the caller's."""
        kw: dict = {}
        for key, v in options.items():
            if key == "coil":
                kw[key] = v
                continue
            try:
                kw[key] = float(v)
            except ValueError:
                raise CoilOptionError(f"{where}{key}={v!r} is not a number") from None
        try:
            return cls(**kw)
        except CoilOptionError as exc:
            raise CoilOptionError(f"{where}{exc}") from None

    def options(self) -> dict[str, str]:
        """The URL options that give this spec (the values that differ from the defaults)."""
        base = CoilSpec()
        return {f.name: str(getattr(self, f.name)) for f in fields(self)
                if getattr(self, f.name) != getattr(base, f.name)}

    def gains(self, robot: RobotParams | None = None) -> tuple[float, float]:
        if self.coil == "lag":
            r = robot or RobotParams()
            dflt = (r.gain_left, r.gain_right)
        else:
            dflt = self.THERMAL_GAINS
        return (dflt[0] if self.gain_left is None else self.gain_left,
                dflt[1] if self.gain_right is None else self.gain_right)

    def coils(self, robot: RobotParams | None = None) -> list[Coil]:
        """Both coils, cold; a lag's unset values from `robot` (the paper's without one)."""
        g = self.gains(robot)
        if self.coil == "lag":
            r = robot or RobotParams()
            out: list[Coil] = []
            for side in (0, 1):
                m = SmaModel.of(r, side)
                m = replace(m, a_sat=g[side],
                            tau_heat_s=self.tau_heat_s or m.tau_heat_s,
                            tau_cool_s=self.tau_cool_s or m.tau_cool_s,
                            d_sat=self.duty_saturation or m.d_sat)
                out.append(m)
            return out
        th = {k: getattr(self, k) for k in THERMAL_KEYS}
        return [ThermalCoil(gain=g[0], **th), ThermalCoil(gain=g[1], **th)]

    def describe(self, robot: RobotParams | None = None) -> dict:
        """Every value the coils run with (defaults resolved), for a session's record."""
        g = self.gains(robot)
        out: dict = {"coil": self.coil, "gain_left": g[0], "gain_right": g[1]}
        if self.coil == "lag":
            c = self.coils(robot)
            sides = [asdict(m) for m in c]  # type: ignore[call-overload]
            for s in sides:
                s.pop("a", None)
            out.update({"tau_heat_s": sides[0]["tau_heat_s"], "tau_cool_s": sides[0]["tau_cool_s"],
                        "duty_saturation": sides[0]["d_sat"],
                        "model": "first-order lag (model/sma.SmaModel)"})
            return out
        out.update({k: getattr(self, k) for k in THERMAL_KEYS})
        probe = ThermalCoil(**{k: getattr(self, k) for k in THERMAL_KEYS})
        out.update({"model": "thermal wire with hysteresis (board/coils.ThermalCoil)",
                    "time_constant_s": probe.time_constant_s,
                    "dead_zone_duty": probe.dead_zone_duty})
        return out
