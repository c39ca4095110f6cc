"""The simulated board's own logic: waveform and SMA thermal model."""

import numpy as np
import pytest

from inchworm_lab.board.protocol import GaitCommand
from inchworm_lab.board.sim import gait_duty
from inchworm_lab.model.gait import Trapezoid
from inchworm_lab.model.sma import SmaModel


def test_waveform_matches_the_model_gait_every_ms():
    """The board's integer trapezoid equals the model's gait (per unit duty) to rounding."""
    spec = GaitCommand.symmetric(rise_ms=2000, on_ms=4000, fall_ms=500, phase_ms=2000,
                                 period_ms=12000, duty_permille=750)
    gait = Trapezoid(4.0, 2.0, 2.0, 12.0, amplitude=750.0, fall_time_s=0.5).gait()
    t = np.arange(12000)
    al, ar = gait.at(t / 1000.0)
    left = np.array([gait_duty(spec, int(x), 0) for x in t])
    right = np.array([gait_duty(spec, int(x), 1) for x in t])
    assert np.max(np.abs(left - al)) <= 0.5 + 1e-9 and np.max(np.abs(right - ar)) <= 0.5 + 1e-9
    mirrored = GaitCommand.symmetric(rise_ms=2000, on_ms=4000, fall_ms=500, phase_ms=2000,
                                     period_ms=12000, duty_permille=750, direction=-1)
    assert all(gait_duty(mirrored, int(x), 1) == gait_duty(spec, int(x), 0) for x in t[::7])
    assert spec.valid() and not GaitCommand.symmetric(rise_ms=5000).valid()


def test_sma_lags_with_asymmetric_time_constants():
    sma = SmaModel()
    a = [sma.step(1.0, 1e-3) for _ in range(2000)]  # 2 s on
    assert a[349] == pytest.approx(sma.a_sat * (1 - np.exp(-1)), rel=1e-2)  # tau_heat 0.35 s
    assert a[-1] == pytest.approx(sma.a_sat, rel=1e-2)
    b = [sma.step(0.0, 1e-3) for _ in range(1200)]  # cooling, tau 1.2 s
    assert b[-1] == pytest.approx(a[-1] * np.exp(-1), rel=1e-2)
    assert sma.steady(0.5) < 0.5 * sma.a_sat * 1.6  # saturating, monotone
    assert sma.steady(0.25) < sma.steady(0.5) < sma.steady(1.0) == pytest.approx(sma.a_sat)
