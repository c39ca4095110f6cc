"""The simulated rig's physics: the robot the simulated camera films.

It has the shape of the robot calibration (so nothing but what the twin hides biases the
camera's shape fit) but its own contact and friction parameters, which the model does not
know, and it moves by the *dynamic* body-frame model (inertia included: paper eqs. 7-8 with
the momentum kept, model/locomotion.py) under the friction law of its choice, driven by the
coils' actual actuation A(t) (the simulated board's coils, board/coils.py), advanced frame by
frame with its state (the centre of mass and its velocity) carried from call to call. Its
friction drifts slowly along the track (`FrictionDrift`). What it shares with the model and
why that is safe for identification: docs/twin.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..model.friction import Step
from ..model.gait import Gait, Leg
from ..model.locomotion import Locomotion
from ..model.params import RobotParams
from ..model.surrogate import ShapeSurrogate
from ..store import load_surrogate

#: how the hidden robot differs from the calibration (each a factor or an absolute value)
DEFAULT_HIDDEN = {"f_gnd_mm": 0.4, "c_min_mm": 2.5, "mu_low_scale": 0.8, "mu_high_scale": 1.1}
MOTIONS = ("dynamic", "quasi-static")
#: the dynamic twin's ODE tolerance (the dynamic model's rtol; its error is about rtol of the
#: distance the CoM travels, far below the camera's 1e-3 mm)
TWIN_RTOL = 1e-7
#: Chebyshev nodes per smooth piece of the viscous dynamics (the model's default is 24, for
#: legs of seconds; the twin's are 10 ms, over which c, q and g are nearly linear)
TWIN_CHEB_NODES = 12


def hidden_params(robot: RobotParams, f_gnd_mm: float, c_min_mm: float, mu_low_scale: float,
                  mu_high_scale: float, friction_law: str | None = None) -> RobotParams:
    """The twin's robot: the calibration's shape, its own contact and friction (both laws'
    coefficients scaled alike), under `friction_law` (the calibration's when None)."""
    return robot.replace(f_gnd_cm=f_gnd_mm / 10.0, c_min_cm=c_min_mm / 10.0,
                         mu_low_g_per_cm_s=robot.mu_low_g_per_cm_s * mu_low_scale,
                         mu_high_g_per_cm_s=robot.mu_high_g_per_cm_s * mu_high_scale,
                         coulomb_mu_low=robot.coulomb_mu_low * mu_low_scale,
                         coulomb_mu_high=robot.coulomb_mu_high * mu_high_scale,
                         friction_law=friction_law or robot.friction_law)


@dataclass(frozen=True)
class FrictionDrift:
    """Friction that varies slowly along the track: mu_low and mu_high (both laws'
    coefficients) each times 1 + amplitude * s(x), s a seeded sum of three sines of
    wavelengths 100-400 mm (longer than the body, so both feet see nearly one value) with
    weights summing to 1 (|s| <= 1), x the mid-point between the feet (mm on the track). The
    two factors are independent: their ratio, which the quasi-static motion depends on,
    drifts too."""

    amplitude: float = 0.0
    seed: int = 0
    #: per coefficient (low, high): three (wavelength mm, phase rad, weight)
    terms: tuple = ()

    @classmethod
    def seeded(cls, amplitude: float, seed: int) -> FrictionDrift:
        rng = np.random.default_rng([seed, 0x64726966])  # its own stream ("drif")
        terms = []
        for _ in range(2):
            lam = rng.uniform(100.0, 400.0, 3)
            phase = rng.uniform(0.0, 2 * np.pi, 3)
            w = rng.uniform(0.2, 1.0, 3)
            w /= w.sum()
            terms.append(tuple(zip(lam.tolist(), phase.tolist(), w.tolist(), strict=True)))
        return cls(float(amplitude), int(seed), tuple(terms))

    def scales(self, x_mm: float) -> tuple[float, float]:
        """The (mu_low, mu_high) factors at track position x_mm."""
        if self.amplitude == 0.0 or not self.terms:
            return 1.0, 1.0
        low, high = (1.0 + self.amplitude * sum(w * math.sin(2 * math.pi * x_mm / lam + ph)
                                                for lam, ph, w in terms)
                     for terms in self.terms)
        return low, high

    def describe(self) -> dict:
        return {"amplitude": self.amplitude, "seed": self.seed,
                "x": "mid-point between the feet, mm",
                "law": "mu * (1 + amplitude * sum w sin(2 pi x / wavelength + phase))",
                "terms_low": [{"wavelength_mm": a, "phase_rad": b, "weight": c}
                              for a, b, c in (self.terms[0] if self.terms else ())],
                "terms_high": [{"wavelength_mm": a, "phase_rad": b, "weight": c}
                               for a, b, c in (self.terms[1] if self.terms else ())]}


class Twin:
    """Moves the robot along the actuation path it is given, leg by leg (`step_us` each),
    by the dynamic model (or the quasi-static one, `motion`), its state carried between
    calls."""

    def __init__(self, params: RobotParams, x_start_mm: float = 15.0,
                 surrogate: ShapeSurrogate | None = None, step_us: int = 10_000,
                 motion: str = "dynamic", mass_scale: float = 1.0,
                 drift: FrictionDrift | None = None, rtol: float = TWIN_RTOL):
        if motion not in MOTIONS:
            raise ValueError(f"motion must be one of {MOTIONS}, got {motion!r}")
        self.params = params
        self.loc = Locomotion(params, surrogate or load_surrogate(params))
        self.step_us = step_us
        self.motion, self.rtol = motion, rtol
        self.cheb_nodes = TWIN_CHEB_NODES
        self.mass_g = params.mass_g * mass_scale
        self.drift = drift or FrictionDrift()
        self.x_start_mm = x_start_mm
        self.foot_x_mm = x_start_mm
        self.t_us: int | None = None
        self.a = (0.0, 0.0)
        #: the dynamic state: CoM x (cm, from the start's foot) and its velocity (cm/s)
        self.x_com_cm = 0.0
        self.omega_cm_s = 0.0
        #: (board µs, foot x mm) at every step, for the truth at any time
        self.history: list[tuple[int, float]] = []

    def _apply_drift(self) -> None:
        """The friction at the body's mid-point now (held over the next call's legs)."""
        if self.drift.amplitude == 0.0:
            return
        p = self.params
        span_mm = 10.0 * (p.sigma_min_cm + float(self.loc.surrogate.delta_lambda(*self.a)))
        lo, hi = self.drift.scales(self.foot_x_mm + 0.5 * span_mm)
        self.loc.params = p.replace(mu_low_g_per_cm_s=p.mu_low_g_per_cm_s * lo,
                                    mu_high_g_per_cm_s=p.mu_high_g_per_cm_s * hi,
                                    coulomb_mu_low=p.coulomb_mu_low * lo,
                                    coulomb_mu_high=p.coulomb_mu_high * hi)

    def advance(self, path: list[tuple[int, float, float]]) -> float:
        """Follow the actuation samples (board µs, A_L, A_R), in time order and newer than
        the last call, at `step_us` resolution; returns the foot x (mm) at the last one."""
        pts = [p for p in path if self.t_us is None or p[0] > self.t_us]
        if not pts:
            return self.foot_x_mm
        if self.t_us is None:
            self.t_us, self.a = pts[0][0], (max(pts[0][1], 0.0), max(pts[0][2], 0.0))
            self.x_com_cm = float(self.loc.surrogate.com_x(*self.a))
            self.history.append((self.t_us, self.foot_x_mm))
            pts = pts[1:]
            if not pts:
                return self.foot_x_mm
        knots = [(self.t_us, *self.a)]
        for i, (t, al, ar) in enumerate(pts):
            if t - knots[-1][0] < self.step_us and i < len(pts) - 1:
                continue  # thin to one leg per step_us, always ending at the last sample
            knots.append((t, max(al, 0.0), max(ar, 0.0)))
        self._apply_drift()
        if self.motion == "dynamic":
            self._dynamic(np.array(knots, float))
        else:
            self._quasi_static(knots)
        self.t_us, self.a = int(knots[-1][0]), (knots[-1][1], knots[-1][2])
        return self.foot_x_mm

    def _quasi_static(self, knots: list[tuple[int, float, float]]) -> None:
        legs = [Leg(t0 / 1e6, t1 / 1e6, (a0, b0), (a1, b1))
                for (t0, a0, b0), (t1, a1, b1) in zip(knots[:-1], knots[1:], strict=True)]
        for (dx_cm, _), (t, *_) in zip(self.loc.qs_legs(legs), knots[1:], strict=True):
            self.foot_x_mm += dx_cm * 10.0
            self.history.append((int(t), self.foot_x_mm))

    def _dynamic(self, knots: np.ndarray) -> None:
        """The friction law's dynamic plan for these legs (model/friction), piece by piece
        from the state the last call left (as Locomotion.dynamic does for a whole gait from
        rest): the foot is X_com - CoM_x(A) in the body frame."""
        t_s = knots[:, 0] / 1e6
        gait = Gait(t_s - t_s[0], knots[:, 1], knots[:, 2], name="twin")
        plan = self.loc.law.dynamics(self.loc, gait, self.rtol, self.mass_g, self.cheb_nodes, 1)
        x_com, omega = self.x_com_cm, self.omega_cm_s
        t0_us = int(knots[0, 0])
        for piece in plan.pieces:
            if isinstance(piece, Step):  # not from strictly increasing samples; kept exact
                if piece.impulse is not None:
                    omega += piece.impulse / self.mass_g
                continue
            ts, xs, (x_com, omega) = piece(x_com, omega, 0.0)
            self.foot_x_mm = self.x_start_mm + 10.0 * float(xs[-1])
            self.history.append((t0_us + int(round(float(ts[-1]) * 1e6)), self.foot_x_mm))
        self.x_com_cm, self.omega_cm_s = float(x_com), float(omega)

    def describe(self) -> dict:
        return {"motion": self.motion, "friction_law": self.params.friction_law,
                "mass_g": self.mass_g, "leg_us": self.step_us,
                "ode_rtol": self.rtol if self.motion == "dynamic" else None,
                "friction_drift": self.drift.describe()}

    def delta(self, start_us: int, end_us: int) -> float:
        """The foot's displacement (mm) between two board times."""
        a, b = self.foot_at([start_us, end_us])
        return float(b - a)

    def foot_at(self, board_us) -> np.ndarray:
        """The foot x (mm) at board times, linear between steps."""
        h = np.asarray(self.history, float).reshape(-1, 2)
        return np.interp(np.asarray(board_us, float), h[:, 0], h[:, 1])
