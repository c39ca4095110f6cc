"""The simulated board's own logic: waveform and SMA thermal model."""

import numpy as np
import pytest

from inchworm_lab.model.command import GaitCommand, gait_duty
from inchworm_lab.model.gait import Trapezoid
from inchworm_lab.model.sma import SmaModel


def _assert_within_ceilings(duty) -> None:
    """Each coil's duty (one value per board ms) under the compile-time ceilings: duty, the
    longest continuous on-time, and the heat budget over every window (one bucket's slack)."""
    from inchworm_lab.board import sim as S
    budget = S.CEIL_HEAT_PERMILLE * S.HEAT_WINDOW_MS + S.CEIL_DUTY_PERMILLE * (
        S.HEAT_BUCKET_MS + 1)
    for d in duty:
        a = np.array(d)
        assert a.max() <= S.CEIL_DUTY_PERMILLE
        run = np.diff(np.flatnonzero(np.diff(np.r_[0, a > 0, 0])))[::2]
        assert run.size == 0 or run.max() <= S.CEIL_ON_MS + 1
        window = np.convolve(a, np.ones(S.HEAT_WINDOW_MS), "valid") if a.size >= \
            S.HEAT_WINDOW_MS else np.array([a.sum()])
        assert window.max() <= budget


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


# the simulated board keeps the firmware's promises too (firmware/test/test_core.cpp holds the
# C++ to the same): no sequence of host commands exceeds a ceiling or the heat budget
def _commands():
    from hypothesis import strategies as st

    from inchworm_lab.board.protocol import Msg, SideGait, make

    u32 = st.one_of(st.integers(0, 20000), st.sampled_from([0, 1, 2**31, 2**32 - 1]))
    side = st.builds(SideGait, u32, st.integers(1, 9000), st.integers(1, 20000), u32,
                     st.integers(0, 1000))
    gait = st.builds(lambda p, a, b: make(Msg.SET_GAIT, 1, p, *[
        v for s in (a, b) for v in (s.start_ms, s.rise_ms, s.on_ms, s.fall_ms,
                                    s.duty_permille)]), st.integers(1, 30000), side, side)
    limits = st.builds(lambda *v: make(Msg.SET_LIMITS, 2, *v), st.integers(0, 1100),
                       st.integers(0, 70000), st.integers(0, 5000), st.integers(0, 300),
                       st.integers(0, 1000), st.sampled_from([0, 1, 1, 2]))  # flags
    simple = st.sampled_from([make(Msg.START, 3, 5), make(Msg.STOP, 4),
                              make(Msg.CLEAR_FAULTS, 5), make(Msg.ESTOP, 6)])
    return st.lists(st.tuples(st.one_of(gait, limits, simple), st.integers(10, 4000)),
                    min_size=1, max_size=25)


@pytest.mark.slow
def test_no_command_sequence_gets_a_coil_past_its_limits():
    from hypothesis import given, settings

    from inchworm_lab.board import sim as S
    from inchworm_lab.board.protocol import Msg, encode, make

    @settings(max_examples=40, deadline=None)
    @given(_commands())
    def check(cmds):
        core = S.SimBoardCore()
        now = 0
        core.on_bytes(encode(make(Msg.CLEAR_FAULTS, 9)), now)
        duty = [[], []]
        for packet, wait_ms in cmds:
            core.on_bytes(encode(packet), now)
            for _ in range(wait_ms):
                now += 1000
                if now % 50_000 == 0:
                    core.on_bytes(encode(make(Msg.HEARTBEAT, 0)), now)
                core.tick(now)
                duty[0].append(core.duty[0])
                duty[1].append(core.duty[1])
            core.out.clear()
        _assert_within_ceilings(duty)

    check()


def _next_gaits():
    from hypothesis import strategies as st

    from inchworm_lab.model.command import GaitCommand, SideGait

    @st.composite
    def gait(draw):
        period = draw(st.integers(150, 9000))
        sides = []
        for _ in range(2):
            start = draw(st.integers(0, period // 3))
            fall = draw(st.sampled_from([0, draw(st.integers(0, min(400, period // 3)))]))
            room = period - start - fall
            on = draw(st.integers(1, room + draw(st.sampled_from([0, 0, 0, 300]))))
            sides.append(SideGait(start, draw(st.integers(1, on)), on, fall,
                                  draw(st.integers(0, 1000))))
        return GaitCommand(period, *sides)
    return st.lists(st.tuples(gait(), st.integers(20, 3000)), min_size=1, max_size=12)


@pytest.mark.slow
def test_no_sequence_of_next_cycle_gaits_breaks_a_ceiling():
    """Next-cycle gaits streamed into a running gait, with every limit at its ceiling: no coil
    exceeds the duty or on-time ceiling or the heat budget; the board accepts exactly what
    `check_next_gait` predicts, and each accepted gait takes over at a cycle boundary."""
    from hypothesis import given, settings

    from inchworm_lab.board import sim as S
    from inchworm_lab.board.protocol import (
        ALLOW_HOTTER,
        AckError,
        GaitCommand,
        Msg,
        check_next_gait,
        encode,
        make,
    )

    @settings(max_examples=25, deadline=None)
    @given(_next_gaits())
    def check(updates):
        core = S.SimBoardCore()
        now = 0
        ceil = (S.CEIL_DUTY_PERMILLE, S.CEIL_ON_MS, S.FLOOR_COOL_MS, S.HEARTBEAT_MS_RANGE[1],
                S.CEIL_HEAT_PERMILLE)
        core.on_bytes(encode(make(Msg.CLEAR_FAULTS, 1)), now)
        core.on_bytes(encode(make(Msg.SET_LIMITS, 2, *ceil, ALLOW_HOTTER)), now)
        first = GaitCommand.symmetric(100, 400, 0, 200, 1500, 600)
        core.on_bytes(encode(make(Msg.SET_GAIT, 3, *first.values())), now)
        core.on_bytes(encode(make(Msg.START, 4, S.MAX_CYCLES)), now)
        duty = [[], []]
        seq = 5
        pending = None  # the gait that must take over at the next boundary
        for g, wait_ms in updates:
            core.out.clear()
            core.on_bytes(encode(make(Msg.SET_NEXT_GAIT, seq, *g.values())), now)
            ack = core.reader.feed(bytes(core.out))  # the board's own bytes, decoded
            err = [p.payload[1] for p in ack if p.type == Msg.ACK and p.seq == seq]
            seq = seq % 250 + 5
            want = check_next_gait(g, *ceil[:2], ceil[4]) if g.valid() else AckError.BAD_VALUE
            assert err == [want]
            if want == AckError.OK:
                pending = g
            swaps, cycle = core.gait_swaps, core.cycle
            for _ in range(wait_ms):
                now += 1000
                if now % 50_000 == 0:
                    core.on_bytes(encode(make(Msg.HEARTBEAT, 0)), now)
                core.tick(now)
                if core.gait_swaps != swaps:  # swapped exactly at a boundary
                    assert core.cycle == cycle + 1 and core.gait == pending
                    swaps, pending = core.gait_swaps, None
                cycle = core.cycle
                duty[0].append(core.duty[0])
                duty[1].append(core.duty[1])
            core.out.clear()
        _assert_within_ceilings(duty)

    check()
