"""The robot as a Cosserat rod (PyElastica): ground nobody here made, for the simulated camera.

The twin (twin.py) moves the calibration's beta-shaped body by the project's own locomotion
equations; this module instead simulates an elastic body with continuum mechanics written by
others (PyElastica, the Gazzola lab's Cosserat rods), so that the camera, the shape fit, the
model's prediction and identification can be tried on a robot whose shape is *not* a beta
curve, whose feet stick and slip on a real contact, and whose coils bend it with forces:

* **the body**: a straight Cosserat rod of the calibration's length L and mass per length
  rho0, with a silicone-like bending stiffness (Dragon Skin 10's small-strain modulus on a
  10 mm-thick section) that stiffens tenfold beyond a curvature where the body's cavities
  close (the paper's "maximum bending curvature beyond which the robot experiences high
  stiffness", Sec. II);
* **each SMA coil**: a tendon under tension T in a channel a fixed distance below the neutral
  axis, along its half of the body (the halves overlap in the middle, as the paper's coils
  do). Its exact effect on the rod (a tendon in a channel parallel to the centre line): each
  end pulled towards the other along the tangent at an offset d, so a couple T d at each end,
  and along the channel the force T dt/ds the curved tendon presses on its channel; the
  body between carries a compressive force T and a bending moment T d: it bends into a hump
  and shortens a little. T = full pull x the coil's transformed fraction A / gain, A being the
  simulated board's coil (board/coils.py: the thermal SMA wire by default) under the commanded
  duty, so the rod is driven by the board's duty through the twin's thermal SMA model;
* **the ground**: a plane under the body's underside (a spring-damper per node against
  penetration) and Coulomb friction with stick (an elasto-plastic anchor per node: the
  node sticks until the tangential force reaches mu_static N, then slides at mu N);
* **the feet (the DFM)**: each end's last few millimetres are the low-friction element (the
  paper's printed AM3300 tip), the rest silicone (high friction). A foot lifted by its coil
  touches with its tip alone and slides; a flat foot grips on its silicone: the paper's
  differential friction, from the geometry of contact instead of a rule. Each zone's
  coefficients are given per sliding direction along the ground (forward +x, backward -x),
  so a directional element (a ratchet) is one option (`dfm="ratchet"`);
* **gravity**, and **markers** at fixed material points (the calibration's marker fractions
  of the rest length), carried by the rod as it deforms.

docs/rod.md states every value, where it comes from, the time step and element count and
their cost, and what the rod's numbers do and do not show. PyElastica is an optional extra
(`pip install -e '.[rod]'`); without it `Rod` raises RodUnavailable (one line, naming the
extra). Units: SI inside the rod (m, kg, s, N, as PyElastica), mm and board µs at the
interface (as the twin's).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace
from typing import Any

import numpy as np
from scipy.interpolate import CubicSpline

from ..errors import InchwormError
from ..model.params import RobotParams

#: the extra that brings PyElastica
EXTRA = "rod"
DFM_KINDS = ("zone", "ratchet")
GRAVITY_M_S2 = 9.81


class RodUnavailable(InchwormError, ImportError):
    """The rod physics needs PyElastica, which is not installed."""


class RodError(InchwormError, ValueError):
    """Rod parameters that cannot describe a body, or a rod that blew up."""


def elastica() -> Any:
    """The `elastica` package (PyElastica), or RodUnavailable naming the extra."""
    try:
        import elastica as ea  # noqa: PLC0415 (optional: only the rod needs it)
    except ImportError:
        raise RodUnavailable("the rod physics needs PyElastica: pip install -e '.[rod]' "
                             "(or pip install pyelastica)") from None
    return ea


def available() -> bool:
    try:
        elastica()
    except RodUnavailable:
        return False
    return True


@dataclass(frozen=True)
class RodParams:
    """The rod robot. Units in the names; docs/rod.md gives each value's source.

    length_mm, rho0_g_per_cm: the calibration's L and mass per length (`of(robot)`).
    radius_mm: the circular section's radius for the bending, twisting, shear and
        rotational inertia (a 10 mm-thick bending section: the body under its cavities);
        its density is set so that the mass per length is rho0 (the section's area does not
        set the mass).
    silicone_density_kg_m3: Dragon Skin 10's 1.07 g/cm^3: the whole section's area is
        rho0 / density (4.5 cm^2 for the paper's robot), which sets the stretching
        stiffness E A.
    youngs_modulus_pa: the silicone's small-strain modulus (Dragon Skin 10: about 0.2 MPa);
        shear modulus E / 3 (incompressible).
    stiffening_curvature_per_m, stiffening_factor: beyond this curvature (the cavities
        closed) the bending stiffness grows by (1 + factor).
    contact_radius_mm: the centre line's height above the ground where the underside
        touches (the drawn body's half thickness: on the ground the centre line lies at the
        scene's z = 0, as the shape model's feet do).
    coil_offset_mm: the coils' channel below the neutral axis.
    coil_left, coil_right: each coil's span, fractions of the rest length from the left foot.
    coil_pull_n: a coil's tension at full transformation (A = gain).
    dfm_length_mm: each foot's low-friction element, from the body's end.
    mu_body, mu_dfm: kinetic Coulomb coefficients (forward, backward) of the silicone and of
        the DFM element; static ones are these times static_ratio.
    ground_stiffness_n_per_m2, stick_stiffness_n_per_m2: the ground's normal spring and the
        friction anchor's tangential spring, per metre of body (node springs scale with the
        node's length, so the static sag and the stick's creep do not depend on the mesh).
    ground_damping_ratio: of the normal spring-damper (1: critical).
    elements, dt_us: the discretisation (docs/rod.md: cost and convergence).
    filter_order: PyElastica's Laplace dissipation filter on the rod's velocities (damps the
        mesh-scale modes, not the body's motion).
    air_damping_per_s: a linear drag on every velocity (0: none; tests use it to reach a
        static equilibrium quickly).
    gravity_m_s2: g (tests switch it off).
    """

    length_mm: float = 89.0
    rho0_g_per_cm: float = 4.8
    radius_mm: float = 5.0
    youngs_modulus_pa: float = 2.0e5
    silicone_density_kg_m3: float = 1070.0
    stiffening_curvature_per_m: float = 25.0
    stiffening_factor: float = 9.0
    contact_radius_mm: float = 1.5
    coil_offset_mm: float = 4.0
    coil_left: tuple[float, float] = (0.05, 0.60)
    coil_right: tuple[float, float] = (0.40, 0.95)
    coil_pull_n: float = 1.5
    dfm_length_mm: float = 2.5
    dfm: str = "zone"
    mu_body: tuple[float, float] = (0.8, 0.8)
    mu_dfm: tuple[float, float] = (0.2, 0.2)
    static_ratio: float = 1.25
    ground_stiffness_n_per_m2: float = 2.5e5
    stick_stiffness_n_per_m2: float = 2.5e5
    ground_damping_ratio: float = 1.0
    elements: int = 20
    dt_us: float = 200.0
    filter_order: int = 4
    air_damping_per_s: float = 0.0
    gravity_m_s2: float = GRAVITY_M_S2

    def __post_init__(self) -> None:
        pos = ("length_mm", "rho0_g_per_cm", "radius_mm", "youngs_modulus_pa",
               "stiffening_curvature_per_m", "contact_radius_mm", "coil_offset_mm",
               "static_ratio", "silicone_density_kg_m3", "ground_stiffness_n_per_m2",
               "stick_stiffness_n_per_m2",
               "ground_damping_ratio", "dt_us")
        for k in pos:
            v = getattr(self, k)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise RodError(f"rod parameter {k} must be a positive number, got {v!r}")
        for k in ("stiffening_factor", "coil_pull_n", "dfm_length_mm", "air_damping_per_s",
                  "gravity_m_s2"):
            v = getattr(self, k)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise RodError(f"rod parameter {k} must be a number >= 0, got {v!r}")
        if not (isinstance(self.elements, int) and 6 <= self.elements <= 400):
            raise RodError(f"rod elements must be an integer in [6, 400], got "
                           f"{self.elements!r}")
        if not 1 <= self.filter_order <= 12:
            raise RodError(f"filter_order must be in [1, 12], got {self.filter_order}")
        for k in ("coil_left", "coil_right"):
            a, b = getattr(self, k)
            if not 0.0 <= a < b <= 1.0:
                raise RodError(f"{k} = {(a, b)}: a span 0 <= start < end <= 1 of the length")
        for k in ("mu_body", "mu_dfm"):
            if len(getattr(self, k)) != 2 or not all(0 <= m <= 5 for m in getattr(self, k)):
                raise RodError(f"{k} must be (forward, backward) coefficients in [0, 5]")
        if self.dfm not in DFM_KINDS:
            raise RodError(f"dfm must be one of {DFM_KINDS}, got {self.dfm!r}")
        if self.dfm_length_mm * 2 >= self.length_mm:
            raise RodError("the two DFM elements cover the whole body")

    @classmethod
    def of(cls, robot: RobotParams, **changes: Any) -> RodParams:
        """The rod of a robot calibration: its L and rho0 (and its Coulomb coefficients as
        the silicone's and the DFM's, both ways), with `changes`."""
        kw: dict[str, Any] = {"length_mm": robot.length_cm * 10.0,
                              "rho0_g_per_cm": robot.rho0_g_per_cm,
                              "mu_body": (robot.coulomb_mu_high,) * 2,
                              "mu_dfm": (robot.coulomb_mu_low,) * 2}
        kw.update(changes)
        if kw.get("dfm") == "ratchet" and "mu_dfm" not in changes:
            # the directional element: slides forward on its low coefficient, grips backward
            kw["mu_dfm"] = (robot.coulomb_mu_low, robot.coulomb_mu_high)
        return cls(**kw)

    @property
    def dt_s(self) -> float:
        return self.dt_us * 1e-6

    @property
    def mass_g(self) -> float:
        return self.rho0_g_per_cm * self.length_mm / 10.0

    @property
    def bending_stiffness_n_m2(self) -> float:
        """E I of the open (uncollapsed) section."""
        r = self.radius_mm * 1e-3
        return self.youngs_modulus_pa * math.pi * r ** 4 / 4.0

    @property
    def section_area_m2(self) -> float:
        """The body's section: its mass per length at the silicone's density."""
        return self.rho0_g_per_cm * 0.1 / self.silicone_density_kg_m3

    @property
    def axial_stiffness_n(self) -> float:
        """E A of the whole section (the cavities cut the bending section, not this)."""
        return self.youngs_modulus_pa * self.section_area_m2

    def free_curvature_per_m(self, tension_n: float) -> float:
        """The curvature a coil's tension gives a free, weightless rod along its span (below
        the stiffening curvature): T d / E I."""
        return tension_n * self.coil_offset_mm * 1e-3 / self.bending_stiffness_n_m2

    def describe(self) -> dict:
        out = asdict(self)
        out.update({"mass_g": self.mass_g, "bending_stiffness_n_m2": self.bending_stiffness_n_m2,
                    "axial_stiffness_n": self.axial_stiffness_n,
                    "model": "Cosserat rod (PyElastica), tendon coils, Coulomb ground with "
                             "stick, DFM friction zones (experiment/rod.py, docs/rod.md)"})
        return out


class _Tendon:
    """One coil: a tendon of tension `tension_n` in a channel at `offset_m` below the centre
    line (along -d1, the director that points up on the resting rod) over elements
    [first, last). The forces: +T t at the first node, -T t at the last one, T (t_j -
    t_(j-1)) at the nodes between (the curved tendon pressing on its channel; they sum to
    zero), and the couples of the end forces' offset, +-T d about d2, in the material frame."""

    def __init__(self, first: int, last: int, offset_m: float):
        self.first, self.last, self.offset_m = first, last, offset_m
        self.tension_n = 0.0

    def apply_forces(self, rod: Any) -> None:
        t_n = self.tension_n
        if t_n == 0.0:
            return
        a, b = self.first, self.last
        tan = rod.tangents[:, a:b]
        f = rod.external_forces
        f[:, a] += t_n * tan[:, 0]
        f[:, b] -= t_n * tan[:, -1]
        f[:, a + 1:b] += t_n * (tan[:, 1:] - tan[:, :-1])

    def apply_torques(self, rod: Any) -> None:
        if self.tension_n == 0.0:
            return
        m = self.offset_m * self.tension_n
        rod.external_torques[1, self.first] += m
        rod.external_torques[1, self.last - 1] -= m


class _Stiffening:
    """The cavities' closure: beyond |kappa| > kappa_c the bending couple gains factor x B
    (|kappa| - kappa_c), distributed to the elements as the rod's own bending couple is
    (the difference of the couples at the Voronoi points)."""

    def __init__(self, kappa_c: float, factor: float):
        self.kappa_c, self.factor = kappa_c, factor

    def apply_torques(self, rod: Any) -> None:
        if self.factor == 0.0:
            return
        kb = rod.kappa[1]
        excess = np.sign(kb) * np.maximum(np.abs(kb) - self.kappa_c, 0.0)
        if not excess.any():
            return
        c = self.factor * rod.bend_matrix[1, 1] * excess
        tq = rod.external_torques[1]
        tq[:-1] += c
        tq[1:] -= c


class _Ground:
    """The plane z = 0 under the rod's underside (the centre line at contact_radius above
    it), a spring-damper per node, and Coulomb friction along x with stick: each touching
    node has an anchor; the trial force -k_t (x - anchor) - c_t v holds while within
    mu_static N (stick), else the node slides at mu N and its anchor follows at mu N / k_t.
    mu per node and per sliding direction (the DFM zones)."""

    def __init__(self, p: RodParams, rest_s_m: np.ndarray, x0_m: np.ndarray):
        n = rest_s_m.size
        ds = np.diff(rest_s_m)
        w = np.zeros(n)
        w[:-1] += ds / 2
        w[1:] += ds / 2
        rho = p.rho0_g_per_cm * 0.1                   # kg/m
        self.kn = p.ground_stiffness_n_per_m2 * w
        self.cn = 2.0 * p.ground_damping_ratio * np.sqrt(p.ground_stiffness_n_per_m2 * rho) * w
        self.kt = p.stick_stiffness_n_per_m2 * w
        self.ct = 2.0 * np.sqrt(p.stick_stiffness_n_per_m2 * rho) * w
        self.rc = p.contact_radius_mm * 1e-3
        length = rest_s_m[-1]
        tip = p.dfm_length_mm * 1e-3
        # each node's share of the DFM element: the part of its length (half an element
        # each side) that lies on the element, so that the element's size, not the mesh,
        # sets how much of a foot slides on it
        lo = rest_s_m - np.concatenate([[0.0], ds / 2])
        hi = rest_s_m + np.concatenate([ds / 2, [0.0]])
        on = (np.clip(hi, 0.0, tip) - np.clip(lo, 0.0, tip)
              + np.clip(hi, length - tip, length) - np.clip(lo, length - tip, length))
        share = np.clip(on / w, 0.0, 1.0)
        self.dfm_share = share
        self.dfm = share > 0.5
        self.mu_fwd = share * p.mu_dfm[0] + (1.0 - share) * p.mu_body[0]
        self.mu_bwd = share * p.mu_dfm[1] + (1.0 - share) * p.mu_body[1]
        self.static = p.static_ratio
        self.anchor = x0_m.copy()
        self.normal_n = np.zeros(n)

    def apply_forces(self, rod: Any) -> None:
        x = rod.position_collection
        v = rod.velocity_collection
        pen = self.rc - x[2]
        touch = pen > 0.0
        normal = np.where(touch, self.kn * pen - self.cn * v[2], 0.0)
        np.maximum(normal, 0.0, out=normal)
        self.normal_n = normal
        f = rod.external_forces
        f[2] += normal
        trial = -self.kt * (x[0] - self.anchor) - self.ct * v[0]
        # the force opposes sliding: forward sliding (trial < 0) meets the forward coefficient
        mu = np.where(trial < 0.0, self.mu_fwd, self.mu_bwd)
        slide = np.abs(trial) > self.static * mu * normal
        s = np.sign(trial)
        fx = np.where(slide, s * mu * normal, trial)
        fx[~touch] = 0.0
        f[0] += fx
        kt = self.kt
        self.anchor = np.where(touch, np.where(slide, x[0] + s * mu * normal / kt,
                                               self.anchor), x[0])


class Rod:
    """The rod robot on the ground, advanced along the coils' actuation samples (board µs,
    A_L, A_R) with its state carried from call to call, as the twin is (twin.Twin's
    interface: `advance`, `a`, `t_us`, `foot_x_mm`, `history`, `delta`, `foot_at`,
    `describe`), plus the body it films: `centreline_mm()` and `markers_mm()`."""

    def __init__(self, params: RodParams, gains: tuple[float, float],
                 marker_fractions: np.ndarray, x_start_mm: float = 15.0,
                 settle_s: float = 0.3):
        ea = elastica()
        if min(gains) <= 0:
            raise RodError(f"coil gains must be > 0, got {gains}")
        self.params, self.gains = params, (float(gains[0]), float(gains[1]))
        p = params
        n = p.elements
        length = p.length_mm * 1e-3
        r = p.radius_mm * 1e-3
        rho = p.rho0_g_per_cm * 0.1
        self.x_start_mm = x_start_mm
        rod = ea.CosseratRod.straight_rod(
            n, np.array([x_start_mm * 1e-3, 0.0, p.contact_radius_mm * 1e-3]),
            np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0]), length, r,
            rho / (math.pi * r * r), youngs_modulus=p.youngs_modulus_pa,
            shear_modulus=p.youngs_modulus_pa / 3.0)
        # the stretching stiffness of the whole section (the cavities weaken the bending,
        # not the stretching): E A with A the section's area at the silicone's density
        rod.shear_matrix[2, 2, :] = p.axial_stiffness_n
        self.rod = rod
        rest_s = np.concatenate([[0.0], np.cumsum(np.asarray(rod.rest_lengths, float))])
        self.rest_s_m = rest_s
        self.marker_fractions = np.asarray(marker_fractions, float)
        if self.marker_fractions.size and not (
                np.all(self.marker_fractions >= 0) and np.all(self.marker_fractions <= 1)):
            raise RodError("marker fractions must lie in [0, 1]")

        def span(frac: tuple[float, float]) -> tuple[int, int]:
            a = int(round(frac[0] * n))
            b = max(int(round(frac[1] * n)), a + 2)
            return a, min(b, n)

        off = p.coil_offset_mm * 1e-3
        self.coils = (_Tendon(*span(p.coil_left), off), _Tendon(*span(p.coil_right), off))
        self.ground = _Ground(p, rest_s, np.asarray(rod.position_collection[0], float))
        parts: list[Any] = [self.ground, *self.coils,
                            _Stiffening(p.stiffening_curvature_per_m, p.stiffening_factor)]

        no_forces: Any = ea.NoForces
        bases: tuple[Any, ...] = (ea.BaseSystemCollection, ea.Forcing, ea.Damping)

        class Forcing(no_forces):
            def __init__(self, part: Any):
                self.part = part

            def apply_forces(self, system: Any, time: Any = 0.0) -> None:
                if hasattr(self.part, "apply_forces"):
                    self.part.apply_forces(system)

            def apply_torques(self, system: Any, time: Any = 0.0) -> None:
                if hasattr(self.part, "apply_torques"):
                    self.part.apply_torques(system)

        sim = type("RodSimulator", bases, {})()
        sim.append(rod)
        if p.gravity_m_s2 > 0:
            sim.add_forcing_to(rod).using(ea.GravityForces,
                                          acc_gravity=np.array([0.0, 0.0, -p.gravity_m_s2]))
        for part in parts:
            sim.add_forcing_to(rod).using(Forcing, part=part)
        sim.dampen(rod).using(ea.LaplaceDissipationFilter, filter_order=p.filter_order)
        if p.air_damping_per_s > 0:
            sim.dampen(rod).using(ea.AnalyticalLinearDamper, time_step=np.float64(p.dt_s),
                                  uniform_damping_constant=p.air_damping_per_s)
        sim.finalize()
        from elastica.timestepper.symplectic_steppers import PositionVerlet  # noqa: PLC0415
        self._sim, self._stepper = sim, PositionVerlet()
        self._time = np.float64(0.0)
        self._bound_m = 2.0 * length  # no body part ever rises a body length: it blew up
        self.steps = 0
        self.t_us: int | None = None
        self.a = (0.0, 0.0)
        self.history: list[tuple[int, float]] = []
        self.settle_s = settle_s
        if settle_s > 0:  # onto the ground under its weight, before the board's time starts
            self._run(np.zeros(int(round(settle_s / p.dt_s))), np.zeros(1), np.zeros(1))

    # -- stepping -------------------------------------------------------------------------

    def _run(self, t_rel_s: np.ndarray, a_l: np.ndarray, a_r: np.ndarray) -> None:
        """One step per entry of t_rel_s, each coil's tension from its actuation at that
        step's time (a_l, a_r given per step, or one value held)."""
        pull = self.params.coil_pull_n
        tl = pull * np.clip(np.broadcast_to(a_l, t_rel_s.shape) / self.gains[0], 0.0, None)
        tr = pull * np.clip(np.broadcast_to(a_r, t_rel_s.shape) / self.gains[1], 0.0, None)
        dt = np.float64(self.params.dt_s)
        step, sim = self._stepper.step, self._sim
        left, right = self.coils
        t = self._time
        for i in range(t_rel_s.size):
            left.tension_n = float(tl[i])
            right.tension_n = float(tr[i])
            t = step(sim, t, dt)
        self._time = t
        self.steps += t_rel_s.size
        pos = self.rod.position_collection
        if not (np.all(np.isfinite(pos)) and float(np.abs(pos[2]).max()) < self._bound_m):
            raise RodError(f"the rod blew up at t = {float(t):.4f} s (time step "
                           f"{self.params.dt_us} µs too large for {self.params.elements} "
                           "elements and these stiffnesses; docs/rod.md)")

    def advance(self, path: list[tuple[int, float, float]]) -> float:
        """Follow the actuation samples (board µs, A_L, A_R), newer than the last call's, A
        linear between them; returns the left foot's x (mm) at the last one."""
        pts = [q for q in path if self.t_us is None or q[0] > self.t_us]
        if not pts:
            return self.foot_x_mm
        if self.t_us is None:
            self.t_us, self.a = int(pts[0][0]), (max(pts[0][1], 0.0), max(pts[0][2], 0.0))
            self.history.append((self.t_us, self.foot_x_mm))
            pts = pts[1:]
            if not pts:
                return self.foot_x_mm
        knots = np.array([(self.t_us, *self.a), *pts], float)
        dt_us = self.params.dt_us
        n_steps = int((knots[-1, 0] - knots[0, 0]) // dt_us)
        if n_steps > 0:
            t_step = knots[0, 0] + dt_us * np.arange(n_steps)  # each step's start, board µs
            self._run(t_step, np.interp(t_step, knots[:, 0], knots[:, 1]),
                      np.interp(t_step, knots[:, 0], knots[:, 2]))
            # the rod's clock is whole steps: the remainder is carried to the next call
            self.t_us = int(round(knots[0, 0] + dt_us * n_steps))
            a_end = (float(np.interp(self.t_us, knots[:, 0], knots[:, 1])),
                     float(np.interp(self.t_us, knots[:, 0], knots[:, 2])))
            self.a = (max(a_end[0], 0.0), max(a_end[1], 0.0))
            self.history.append((self.t_us, self.foot_x_mm))
        return self.foot_x_mm

    # -- what it shows --------------------------------------------------------------------

    @property
    def foot_x_mm(self) -> float:
        """The left end's x on the track (mm)."""
        return float(self.rod.position_collection[0, 0]) * 1e3

    def centreline_mm(self) -> np.ndarray:
        """The centre line's nodes (n + 1, 2) = (x, z) mm in the scene's plane: x along the
        track, z = 0 where the centre line lies on the ground (the underside touching)."""
        p = self.rod.position_collection
        return np.column_stack([p[0] * 1e3, (p[2] - self.params.contact_radius_mm * 1e-3) * 1e3])

    def _spline(self) -> CubicSpline:
        """The centre line as a cubic spline through the nodes in the rest arclength (the
        material coordinate): the drawn body and its markers come from this one curve."""
        return CubicSpline(self.rest_s_m, self.centreline_mm(), axis=0)

    def curve_mm(self, points: int = 200) -> np.ndarray:
        """The centre line (points, 2) mm in the scene's plane, smooth between the nodes."""
        return self._spline()(np.linspace(0.0, self.rest_s_m[-1], points))

    def material_points_mm(self, fractions: np.ndarray) -> np.ndarray:
        """The points at these fractions of the rest length (material points: they move with
        the body), (k, 2) mm in the scene's plane, on the spline through the nodes."""
        return self._spline()(np.asarray(fractions, float) * self.rest_s_m[-1])

    def markers_mm(self) -> np.ndarray:
        return self.material_points_mm(self.marker_fractions)

    def length_mm(self) -> float:
        """The centre line's present length (mm): L at rest, shorter under a coil's pull."""
        c = self.centreline_mm()
        return float(np.hypot(*np.diff(c, axis=0).T).sum())

    def feet_distance_mm(self) -> float:
        c = self.centreline_mm()
        return float(c[-1, 0] - c[0, 0])

    def normal_load_n(self) -> np.ndarray:
        return self.ground.normal_n.copy()

    def describe(self) -> dict:
        return {"physics": "rod", "rod": self.params.describe(), "gains": list(self.gains),
                "coil_spans_elements": [[c.first, c.last] for c in self.coils],
                "dfm_share_of_end_nodes": self.ground.dfm_share[:4].round(4).tolist(),
                "settle_s": self.settle_s, "steps": self.steps,
                "pyelastica": _version()}

    def delta(self, start_us: int, end_us: int) -> float:
        a, b = self.foot_at([start_us, end_us])
        return float(b - a)

    def foot_at(self, board_us: Any) -> np.ndarray:
        h = np.asarray(self.history, float).reshape(-1, 2)
        if h.size == 0:
            return np.full(np.shape(board_us), self.foot_x_mm)
        return np.interp(np.asarray(board_us, float), h[:, 0], h[:, 1])


def _version() -> str:
    try:
        from importlib.metadata import version  # noqa: PLC0415
        return version("pyelastica")
    except Exception:  # noqa: BLE001 (a record's detail, never a failure)
        return "unknown"


def with_changes(params: RodParams, **changes: Any) -> RodParams:
    try:
        return replace(params, **changes)
    except TypeError as exc:
        raise RodError(str(exc)) from None
