"""Stitch layout and the tick-by-tick sequencer, against hand arithmetic.

The emulated power source here is the ideal one (the arc is reported on the
tick after ARC_ON/CRATER is commanded and off the tick after it is not),
unless a test needs a faulty one.
"""
from __future__ import annotations

from dataclasses import replace

import pytest

from canbus.errors import UserError
from firmware_py.pattern.stitch import (ArcFeedback, ArcLossPolicy, ArcMode, ArcSettings, CraterSettings,
                                        MotionSettings, SequenceFault, StitchSection, StitchSequencer,
                                        StitchSpan, StitchState, continuous, layout_stitches)
from firmware_py.pattern.stitch import LENGTH_TOL_MM, STITCH_REMAINDER_MIN_MM

ARC = ArcSettings(current_a=180, voltage_v=22, wire_feed_m_min=6.5, preflow_s=0.3, ignition_timeout_s=1.5,
                  ignition_retries=2, retract_s=0.1, burnback_s=0.08, postflow_s=0.5)
TIME_CRATER = CraterSettings(mode="time", time_s=0.4, current_a=120, voltage_v=18)
MOTION = MotionSettings(tick_hz=1000, travel_speed_mm_s=7.0, air_speed_mm_s=150.0, accel_mm_s2=1000.0)


def starts(spans):
    return [pytest.approx(s.start_mm) for s in spans]


# ---- layout ------------------------------------------------------------------------------

def test_layout_380mm_distributes_pitch_so_last_stitch_ends_at_seam_end():
    # (380 - 30)/80 = 4.375: 4 gaps give pitch 87.5 (7.5 off), 5 gaps give 70 (10 off) -> 87.5.
    spans = layout_stitches(380.0, [StitchSection(30.0, 80.0)]).spans
    assert [s.start_mm for s in spans] == starts([StitchSpan(x, 0) for x in (0, 87.5, 175, 262.5, 350)])
    assert all(s.length_mm == pytest.approx(30.0) for s in spans)
    assert spans[-1].end_mm == 380.0


def test_layout_prefers_the_nearer_pitch_denser_side():
    # (400 - 30)/80 = 4.625: 4 gaps -> 92.5 (12.5 off), 5 gaps -> 74 (6 off).
    spans = layout_stitches(400.0, [StitchSection(30.0, 80.0)]).spans
    assert [s.start_mm for s in spans] == starts([StitchSpan(x, 0) for x in (0, 74, 148, 222, 296, 370)])


def test_layout_exact_fit_keeps_the_programmed_pitch():
    spans = layout_stitches(350.0, [StitchSection(30.0, 80.0)]).spans
    assert [s.start_mm for s in spans] == starts([StitchSpan(x, 0) for x in (0, 80, 160, 240, 320)])


def test_layout_never_lets_stitches_touch():
    # (100 - 30)/31 = 2.26: 3 gaps would give pitch 23.3 < 30 (overlap) -> 2 gaps, pitch 35.
    spans = layout_stitches(100.0, [StitchSection(30.0, 31.0)]).spans
    assert [s.start_mm for s in spans] == starts([StitchSpan(x, 0) for x in (0, 35, 70)])


def test_layout_short_seam_and_continuous_seam_are_one_stitch():
    assert layout_stitches(20.0, [StitchSection(30.0, 80.0)]).spans == (StitchSpan(0.0, 20.0),)
    assert layout_stitches(380.0, continuous(380.0)).spans == (StitchSpan(0.0, 380.0),)


def test_layout_multi_section():
    # Section 1: 2 x 20 mm every 50 mm -> 0-20, 50-70, next section at 100.
    # Section 2 fills 400 mm with 40 mm stitches near pitch 100: 360/100 = 3.6 -> 4 gaps of 90.
    spans = layout_stitches(500.0, [StitchSection(20.0, 50.0, 2), StitchSection(40.0, 100.0)]).spans
    assert [(s.start_mm, s.end_mm) for s in spans] == [
        (0, 20), (50, 70), (100, 140), (190, 230), (280, 320), (370, 410), (460, 500)]


def test_layout_explicit_last_count_must_reach_the_seam_end():
    assert len(layout_stitches(350.0, [StitchSection(30.0, 80.0, 5)]).spans) == 5
    with pytest.raises(UserError, match=r"stitch\.count: 5 stitches end at 350 mm, the seam is 380 mm"):
        layout_stitches(380.0, [StitchSection(30.0, 80.0, 5)])
    with pytest.raises(UserError, match=r"stitch\.section\[0\]\.count: required"):
        layout_stitches(380.0, [StitchSection(30.0, 80.0), StitchSection(30.0, 80.0)])


def test_layout_welds_the_remainder_shortened_to_the_seam_end():
    # 50 mm, 30 mm every 40 mm: two full stitches cannot both end at 50 without touching, so the
    # pitch stays 40 and the second stitch is the 10 mm left (once refused).
    layout = layout_stitches(50.0, [StitchSection(30.0, 40.0)])
    assert layout.spans == (StitchSpan(0.0, 30.0), StitchSpan(40.0, 50.0)) and layout.skipped is None


def test_layout_skips_the_remainder_when_asked_or_below_the_minimum():
    skip = layout_stitches(50.0, [StitchSection(30.0, 40.0)], remainder="skip")
    assert skip.spans == (StitchSpan(0.0, 30.0),) and skip.skipped == StitchSpan(40.0, 50.0)
    assert skip.skipped_reason == 'stitch.remainder = "skip"'
    short = layout_stitches(40.5, [StitchSection(30.0, 40.0)])          # 0.5 mm left, below 1 mm
    assert short.spans == (StitchSpan(0.0, 30.0),) and short.skipped == StitchSpan(40.0, 40.5)
    assert short.skipped_reason == "shorter than the 1 mm a remainder must have"


def test_layout_remainder_error_refuses_naming_the_key():
    with pytest.raises(UserError, match=r'^seam\[1\]\.stitch\.remainder: "error", and seam\[1\]\.stitch\'s 30 mm '
                                        r'stitches every 40 mm leave a 10 mm stitch at the seam end \(50 mm\)'):
        layout_stitches(50.0, [StitchSection(30.0, 40.0)], "seam[1].stitch", "error")
    with pytest.raises(UserError, match=r'^stitch\.remainder: "error", .* leave a 20 mm stitch'):
        layout_stitches(20.0, [StitchSection(30.0, 80.0)], remainder="error")
    # Full stitches at both ends (the pitch redistributed) leave no remainder to refuse.
    assert len(layout_stitches(380.0, [StitchSection(30.0, 80.0)], remainder="error").spans) == 5


def test_layout_seam_ending_inside_the_last_gap_has_no_remainder():
    layout = layout_stitches(35.0, [StitchSection(30.0, 40.0)], remainder="error")
    assert layout.spans == (StitchSpan(0.0, 30.0),) and layout.skipped is None


def test_layout_refuses_to_skip_the_only_stitch():
    with pytest.raises(UserError, match=r"^stitch\.remainder: the only stitch, 20 mm to the seam end, would be "
                                        r"skipped \(stitch\.remainder = \"skip\"\); nothing is left to weld$"):
        layout_stitches(20.0, [StitchSection(30.0, 80.0)], remainder="skip")
    with pytest.raises(UserError, match=r"^stitch\.remainder: the only stitch, 0\.5 mm .* \(shorter than the 1 mm"):
        layout_stitches(0.5, [StitchSection(30.0, 80.0)])


def test_layout_remainder_after_sections():
    # Section 0: 2 x 10 mm every 20 mm (to 40); the last fills 25 mm with 15 mm every 20: 15 + 5 left.
    layout = layout_stitches(65.0, [StitchSection(10.0, 20.0, 2), StitchSection(15.0, 20.0)])
    assert [(s.start_mm, s.end_mm) for s in layout.spans] == [(0, 10), (20, 30), (40, 55), (60, 65)]


# ---- sequencer helpers -------------------------------------------------------------------

def run(seq, source=None, max_ticks=200_000):
    """Drive ``seq`` until it emits a DONE/FAULT command (the last entry of the log).

    ``source(prev_cmd, tick) -> ArcFeedback``, the ideal power source by default.
    """
    source = source or (lambda prev, k: ArcFeedback(arc_established=prev is not None and prev.arc_on))
    log, prev = [], None
    for k in range(max_ticks):
        prev = seq.step(source(prev, k))
        log.append(prev)
        if prev.state in (StitchState.DONE, StitchState.FAULT):
            return log
    raise AssertionError("sequence did not finish")


def runs(log):
    """[(state, ticks)] of consecutive ticks in the same state."""
    out = []
    for c in log:
        if out and out[-1][0] is c.state:
            out[-1][1] += 1
        else:
            out.append([c.state, 1])
    return [tuple(r) for r in out]


def in_state(log, state):
    return [c for c in log if c.state is state]


# ---- timing ------------------------------------------------------------------------------

def test_single_stitch_timing_in_ticks():
    seq = StitchSequencer([StitchSpan(0.0, 30.0)], ARC, TIME_CRATER, MOTION)
    log = run(seq)
    # WELD: 30 mm at 7 mm/s with 1000 mm/s^2 ramps: 30/7 + 7/1000 = 4.292714 s -> 4293 ticks.
    assert runs(log) == [(StitchState.PREFLOW, 300), (StitchState.ARC_START, 1), (StitchState.WELD, 4293),
                         (StitchState.CRATER, 400), (StitchState.ARC_END, 1), (StitchState.BURNBACK, 79),
                         (StitchState.POSTFLOW, 500), (StitchState.DONE, 1)]
    assert all(c.mode is ArcMode.GAS for c in in_state(log, StitchState.PREFLOW))
    weld = in_state(log, StitchState.WELD)
    assert all(c.mode is ArcMode.ARC_ON and (c.current_a, c.voltage_v, c.wire_feed_m_min) == (180, 22, 6.5)
               for c in weld)
    assert weld[-1].s_mm == 30.0 and max(c.speed_mm_s for c in weld) == pytest.approx(7.0)
    # Burnback: 80 ticks (0.08 s) of OFF with the robot still, counted from the OFF command.
    off_still = in_state(log, StitchState.ARC_END) + in_state(log, StitchState.BURNBACK)
    assert len(off_still) == 80 and all(c.mode is ArcMode.OFF and c.s_mm == 30.0 and c.speed_mm_s == 0.0
                                        for c in off_still)
    assert seq.fault is SequenceFault.NONE


def test_durations_scale_with_the_tick_rate():
    seq = StitchSequencer([StitchSpan(0.0, 10.0)], ARC, TIME_CRATER, replace(MOTION, tick_hz=250))
    r = dict(runs(run(seq)))
    # 0.3 s, 0.4 s, 0.5 s at 4 ms.
    assert (r[StitchState.PREFLOW], r[StitchState.CRATER], r[StitchState.POSTFLOW]) == (75, 100, 125)
    assert r[StitchState.ARC_END] + r[StitchState.BURNBACK] == 20


def test_time_crater_holds_position_with_crater_setpoints():
    log = run(StitchSequencer([StitchSpan(0.0, 30.0)], ARC, TIME_CRATER, MOTION))
    crater = in_state(log, StitchState.CRATER)
    # Crater wire feed defaults to 6.5 * 120/180 = 4.3333 m/min.
    assert all(c.mode is ArcMode.CRATER and c.s_mm == 30.0 and c.speed_mm_s == 0.0 for c in crater)
    assert all((c.current_a, c.voltage_v) == (120, 18) for c in crater)
    assert all(c.wire_feed_m_min == pytest.approx(4.33333, abs=1e-4) for c in crater)


def test_back_step_crater_moves_back_into_the_pool():
    crater = CraterSettings(mode="back_step", time_s=0.2, current_a=120, voltage_v=18, back_step_mm=5.0)
    log = run(StitchSequencer([StitchSpan(0.0, 30.0)], ARC, crater, MOTION))
    c = in_state(log, StitchState.CRATER)
    # Back 5 mm at 7 mm/s: 5/7 + 0.007 = 0.721286 s -> 722 ticks, then a 0.2 s hold (200 ticks) at 25 mm.
    assert len(c) == 722 + 200
    assert c[721].s_mm == 25.0 and all(x.s_mm == 25.0 and x.speed_mm_s == 0.0 for x in c[722:])
    assert min(x.speed_mm_s for x in c) == pytest.approx(-7.0)
    assert all(x.mode is ArcMode.CRATER and x.current_a == 120 for x in c)
    assert in_state(log, StitchState.ARC_END)[0].s_mm == 25.0


def test_ramp_down_crater_slows_and_reduces_wire_feed_to_the_stitch_end():
    crater = CraterSettings(mode="ramp_down", time_s=0.4, current_a=120, voltage_v=18, wire_feed_m_min=3.5)
    log = run(StitchSequencer([StitchSpan(0.0, 30.0)], ARC, crater, MOTION))
    c = in_state(log, StitchState.CRATER)
    # The ramp covers v*T/2 = 7*0.4/2 = 1.4 mm: WELD ends at 28.6 mm at full speed.
    assert in_state(log, StitchState.WELD)[-1].s_mm == pytest.approx(28.6)
    assert in_state(log, StitchState.WELD)[-1].speed_mm_s == pytest.approx(7.0)
    assert len(c) == 400 and c[-1].s_mm == pytest.approx(30.0, abs=1e-9)
    # Tick k of 400: speed 7(1 - k/400), setpoints linear from weld to crater values.
    assert c[199].speed_mm_s == pytest.approx(3.5)
    assert (c[199].current_a, c[199].voltage_v, c[199].wire_feed_m_min) == pytest.approx((150, 20, 5.0))
    assert (c[-1].current_a, c[-1].voltage_v, c[-1].wire_feed_m_min) == pytest.approx((120, 18, 3.5))
    assert all(a.speed_mm_s >= b.speed_mm_s for a, b in zip(c, c[1:]))


def test_ramp_down_rejects_stitches_shorter_than_the_ramp():
    crater = CraterSettings(mode="ramp_down", time_s=2.0)
    with pytest.raises(UserError, match=r"arc\.crater\.time_s: ramp-down needs stitches of at least 7\.0245 mm"):
        StitchSequencer([StitchSpan(0.0, 5.0)], ARC, crater, MOTION)


def test_air_moves_between_stitches_and_weave_flags():
    spans = layout_stitches(380.0, [StitchSection(30.0, 80.0)]).spans
    log = run(StitchSequencer(spans, ARC, TIME_CRATER, MOTION, weave_enabled=True))
    air = [c for c in log if c.state is StitchState.AIR_MOVE]
    # 57.5 mm at 150 mm/s, 1000 mm/s^2: 57.5/150 + 0.15 = 0.533333 s -> 534 ticks, 4 air moves.
    assert len(air) == 4 * 534 and all(c.mode is ArcMode.OFF for c in air)
    assert max(c.speed_mm_s for c in air) == pytest.approx(150.0)
    arrivals = [c.s_mm for a, c in zip(log, log[1:]) if a.state is StitchState.AIR_MOVE
                and c.state is StitchState.PREFLOW]
    assert arrivals == [87.5, 175.0, 262.5, 350.0]
    assert in_state(log, StitchState.WELD)[-1].s_mm == 380.0
    assert all(c.weave_active == (c.state is StitchState.WELD) for c in log)
    resets = [c.stitch for c in log if c.weave_reset_phase]
    assert resets == [0, 1, 2, 3, 4]
    log2 = run(StitchSequencer(spans, ARC, TIME_CRATER, MOTION, weave_enabled=True, weave_phase_continuous=True))
    assert [c.stitch for c in log2 if c.weave_reset_phase] == [0]


def test_approach_and_depart_lift():
    motion = replace(MOTION, approach_lift_mm=10.0)
    log = run(StitchSequencer([StitchSpan(0.0, 5.0)], ARC, TIME_CRATER, motion))
    approach = in_state(log, StitchState.APPROACH)
    # 10 mm at a = 1000 mm/s^2 never reaches 150 mm/s: triangle of 2*sqrt(10/1000) = 0.2 s.
    assert len(approach) == 200 and approach[0].lift_mm == pytest.approx(10.0 - 0.0005) and approach[-1].lift_mm == 0
    assert all(c.mode is ArcMode.OFF for c in approach)
    depart = in_state(log, StitchState.DEPART)
    assert len(depart) == 200 and depart[-1].lift_mm == 10.0


# ---- faults and restarts -----------------------------------------------------------------

def test_ignition_retries_then_fault():
    never = lambda prev, k: ArcFeedback(arc_established=False)  # noqa: E731
    log = run(StitchSequencer([StitchSpan(0.0, 30.0)], ARC, TIME_CRATER, MOTION), never)
    assert runs(log) == [(StitchState.PREFLOW, 300), (StitchState.ARC_START, 1500),
                         (StitchState.IGNITION_RETRACT, 100), (StitchState.ARC_START, 1500),
                         (StitchState.IGNITION_RETRACT, 100), (StitchState.ARC_START, 1500),
                         (StitchState.FAULT, 1)]
    assert all(c.mode is ArcMode.WIRE_RETRACT and c.wire_feed_m_min == 1.5
               for c in in_state(log, StitchState.IGNITION_RETRACT))
    assert log[-1].fault is SequenceFault.IGNITION_FAILED and log[-1].mode is ArcMode.OFF


def test_ignition_succeeds_on_the_second_try():
    def source(prev, k):  # no arc during the first attempt (ticks 300..1799)
        return ArcFeedback(arc_established=k >= 1900 and prev is not None and prev.arc_on)
    log = run(StitchSequencer([StitchSpan(0.0, 30.0)], ARC, TIME_CRATER, MOTION), source)
    assert runs(log)[:4] == [(StitchState.PREFLOW, 300), (StitchState.ARC_START, 1500),
                             (StitchState.IGNITION_RETRACT, 100), (StitchState.ARC_START, 1)]
    assert log[-1].state is StitchState.DONE


def arc_drops_once_at(s_loss_mm):
    state = {"dropped": False}

    def source(prev, k):
        if prev is not None and prev.state is StitchState.WELD and prev.s_mm >= s_loss_mm and not state["dropped"]:
            state["dropped"] = True
            return ArcFeedback(arc_established=False)
        return ArcFeedback(arc_established=prev is not None and prev.arc_on)
    return source


def test_arc_loss_restart_backs_up_by_the_overlap():
    policy = ArcLossPolicy(mode="restart", overlap_mm=5.0, max_restarts=3)
    log = run(StitchSequencer([StitchSpan(0.0, 30.0)], ARC, TIME_CRATER, MOTION, policy), arc_drops_once_at(15.0))
    assert [s for s, _ in runs(log)] == [
        StitchState.PREFLOW, StitchState.ARC_START, StitchState.WELD, StitchState.ARC_LOST_STOP,
        StitchState.RESTART_BACKUP, StitchState.PREFLOW, StitchState.ARC_START, StitchState.WELD,
        StitchState.CRATER, StitchState.ARC_END, StitchState.BURNBACK, StitchState.POSTFLOW, StitchState.DONE]
    stop, backup = in_state(log, StitchState.ARC_LOST_STOP), in_state(log, StitchState.RESTART_BACKUP)
    i_loss = log.index(stop[0]) - 1
    s_loss = log[i_loss].s_mm            # where the robot was when the loss was reported
    assert 15.0 <= s_loss < 15.01
    # Deceleration from 7 mm/s at 1000 mm/s^2 covers 7^2/2000 = 0.0245 mm, then back by the 5 mm overlap.
    assert stop[-1].s_mm == pytest.approx(s_loss + 0.0245, abs=1e-9) and stop[-1].speed_mm_s == 0.0
    assert backup[-1].s_mm == pytest.approx(s_loss - 5.0, abs=1e-9)
    assert all(c.mode is ArcMode.OFF and not c.weave_active for c in stop + backup)
    rewelded = log[log.index(backup[-1]) + 1:]
    assert rewelded[0].state is StitchState.PREFLOW and rewelded[0].s_mm == pytest.approx(s_loss - 5.0)
    second_weld = [c for c in rewelded if c.state is StitchState.WELD]
    assert second_weld[0].s_mm == pytest.approx(s_loss - 5.0 + 0.0005)  # 1 ms at 1000 mm/s^2
    assert second_weld[-1].s_mm == 30.0 and not any(c.weave_reset_phase for c in second_weld)


def test_arc_loss_abort_and_restart_limit():
    abort = run(StitchSequencer([StitchSpan(0.0, 30.0)], ARC, TIME_CRATER, MOTION, ArcLossPolicy(mode="abort")),
                arc_drops_once_at(15.0))
    assert abort[-1].state is StitchState.FAULT and abort[-1].fault is SequenceFault.ARC_LOST
    assert abort[-1].mode is ArcMode.OFF and 15.0 <= abort[-1].s_mm < 15.01

    def flaky(prev, k):  # loses the arc after every 50 ticks of WELD
        flaky.weld = flaky.weld + 1 if prev is not None and prev.state is StitchState.WELD else 0
        return ArcFeedback(arc_established=prev is not None and prev.arc_on and flaky.weld < 50)
    flaky.weld = 0
    policy = ArcLossPolicy(mode="restart", overlap_mm=5.0, max_restarts=2)
    log = run(StitchSequencer([StitchSpan(0.0, 30.0)], ARC, TIME_CRATER, MOTION, policy), flaky)
    assert sum(1 for s, _ in runs(log) if s is StitchState.RESTART_BACKUP) == 2
    assert log[-1].fault is SequenceFault.ARC_LOST


def test_wire_stick_and_arc_not_off_faults():
    def sticky(prev, k):
        return ArcFeedback(arc_established=prev is not None and prev.arc_on,
                           wire_stick=prev is not None and prev.state is StitchState.BURNBACK)
    log = run(StitchSequencer([StitchSpan(0.0, 5.0)], ARC, TIME_CRATER, MOTION), sticky)
    assert log[-1].fault is SequenceFault.WIRE_STICK and log[-1].mode is ArcMode.OFF

    def stays_on(prev, k):
        return ArcFeedback(arc_established=prev is not None and (prev.arc_on or prev.state is StitchState.ARC_END))
    log = run(StitchSequencer([StitchSpan(0.0, 5.0)], ARC, TIME_CRATER, MOTION), stays_on)
    assert dict(runs(log))[StitchState.ARC_END] == 500  # arc_off_timeout_s 0.5 s
    assert log[-1].fault is SequenceFault.ARC_NOT_OFF


def test_power_source_fault_ends_with_arc_off():
    def failing(prev, k):
        return ArcFeedback(arc_established=prev is not None and prev.arc_on, power_source_fault=k == 1000)
    log = run(StitchSequencer([StitchSpan(0.0, 30.0)], ARC, TIME_CRATER, MOTION), failing)
    assert len(log) == 1001 and log[-1].fault is SequenceFault.POWER_SOURCE and log[-1].mode is ArcMode.OFF


# ---- properties --------------------------------------------------------------------------

from hypothesis import example, given, settings, strategies as st  # noqa: E402


@settings(max_examples=300, deadline=None)
@given(seam=st.floats(10.0, 3000.0), length=st.floats(5.0, 100.0), gap=st.floats(1.0, 200.0))
@example(seam=75.0, length=24.999999999999986, gap=1.0)    # the denser layout's "gaps" would be 1.4e-14 mm
def test_layout_invariants(seam, length, gap):
    pitch = length + gap
    if length + LENGTH_TOL_MM < seam <= 2 * length + LENGTH_TOL_MM:   # two full stitches cannot have a gap
        layout = layout_stitches(seam, [StitchSection(length, pitch)])
        rest = seam - pitch                      # the programmed pitch kept: the second stitch is cut at the end
        expected = [0.0, length] + ([pitch, seam] if rest >= STITCH_REMAINDER_MIN_MM else [])
        assert [x for s in layout.spans for x in (s.start_mm, s.end_mm)] == pytest.approx(expected)
        assert (layout.skipped is not None) == (LENGTH_TOL_MM < rest < STITCH_REMAINDER_MIN_MM)
        return
    spans = layout_stitches(seam, [StitchSection(length, pitch)]).spans
    assert spans[0].start_mm == 0.0 and spans[-1].end_mm == pytest.approx(seam)
    assert all(b.start_mm > a.end_mm for a, b in zip(spans, spans[1:]))   # a gap between stitches
    if seam <= length + LENGTH_TOL_MM:
        assert spans == (StitchSpan(0.0, seam),)
        return
    assert all(s.length_mm == pytest.approx(length) for s in spans)
    pitches = [b.start_mm - a.start_mm for a, b in zip(spans, spans[1:])]
    assert max(pitches) - min(pitches) < 1e-6 * seam
    # Nearest achievable pitch: moving one stitch more or less would be no closer. A layout is
    # achievable when its gaps are gaps: longer than LENGTH_TOL_MM, as layout_stitches requires.
    n_gaps, used = len(pitches), pitches[0]
    for other in (n_gaps - 1, n_gaps + 1):
        if other >= 1 and (seam - length) / other > length + LENGTH_TOL_MM:
            assert abs(used - pitch) <= abs((seam - length) / other - pitch) + 1e-9


@settings(max_examples=200, deadline=None)
@given(d=st.floats(0.0, 100.0), v=st.floats(2.0, 300.0), a=st.floats(10.0, 5000.0))
def test_trapezoid_respects_limits(d, v, a):
    from firmware_py.pattern.seam import TrapezoidMove

    move = TrapezoidMove.plan(d, v, a)
    dt = 0.004
    n = move.ticks(dt)
    pos = [move.position_mm(k * dt) for k in range(n + 1)]
    assert pos[0] == 0.0 and pos[-1] == d
    assert all(q >= p - 1e-12 for p, q in zip(pos, pos[1:]))
    speeds = [(q - p) / dt for p, q in zip(pos, pos[1:])]
    assert max(speeds, default=0.0) <= v * (1 + 1e-9) + 1e-9
    # Second differences stay within the acceleration bound (one tick of slack at phase joints).
    acc = [abs(s2 - s1) / dt for s1, s2 in zip(speeds, speeds[1:])]
    assert max(acc, default=0.0) <= a * (1 + 1e-6) + 1e-6
