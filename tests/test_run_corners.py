"""Blended corners end to end: examples/box_fillet.toml through the real run, its decoded log (python-can,
cantools) through the independent forward kinematics of ``dh_fk``, judged against the program's numbers and
the blend's analytic shape (tangent angle turn · (3σ² − 2σ³), integrated here by quadrature)."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import quad

import dh_fk
from firmware_py.preflight import preflight
from firmware_py.program import parse_program
from run_log import run_program

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"

# examples/box_fillet.toml: rectangle x 390-470, y -30..30 at z = 100, anticlockwise from (430, -30),
# 7 mm/s, sine 1.5 mm at 1 Hz, default zone 2 mm at the four 90 deg corners, torch down.
VERTICES_MM = np.array([[470.0, -30.0], [470.0, 30.0], [390.0, 30.0], [390.0, -30.0]])
Z_MM, SPEED_MM_S, AMPLITUDE_MM, FREQUENCY_HZ, ZONE_MM = 100.0, 7.0, 1.5, 1.0, 2.0
TRAVEL_MIN_MM_S = 0.5          # docs/program.md: the sanity minimum of travel speeds


def blend_length_mm(zone_mm: float, turn_rad: float) -> float:
    """Length of the blend whose chord spans zone before to zone after the vertex (symmetric curve)."""
    cx = quad(lambda u: math.cos(turn_rad * u * u * (3 - 2 * u)), 0.0, 1.0)[0]
    cy = quad(lambda u: math.sin(turn_rad * u * u * (3 - 2 * u)), 0.0, 1.0)[0]
    return 2.0 * zone_mm * math.cos(turn_rad / 2) / math.hypot(cx, cy)


def to_polyline_mm(p: np.ndarray) -> np.ndarray:
    """Distance (mm) in the plane from each xy row of ``p`` to the closed rectangle through VERTICES_MM."""
    a, b = VERTICES_MM, np.roll(VERTICES_MM, -1, axis=0)
    d = b - a
    u = np.clip(np.einsum("nkj,kj->nk", p[:, None, :] - a[None], d) / np.sum(d * d, axis=1), 0.0, 1.0)
    return np.min(np.linalg.norm(p[:, None, :] - (a[None] + u[..., None] * d[None]), axis=2), axis=1)


@pytest.fixture(scope="module")
def box(tmp_path_factory):
    run = run_program(tmp_path_factory.mktemp("box"), EXAMPLES / "box_fillet.toml")
    assert run.exit_code == 0 and run.report["stitches"] == 1 and run.report["corner_slowdowns"] == []
    t, q = run.setpoints()
    changes = run.arc_changes()
    on = next(tt for tt, m in changes if m == "ARC_ON")
    established = next(tt for tt, s in run.of("WpsStatus") if s["Wps_ArcEstablished"] == 1 and tt > on)
    crater = next(tt for tt, m in changes if m == "CRATER")
    weld = (t >= established) & (t <= crater)
    return t[weld], dh_fk.tcp_mm(q)[weld]


def test_box_stays_within_amplitude_plus_zone_of_the_polyline(box):
    t, tcp = box
    assert np.abs(tcp[:, 2] - Z_MM).max() < 0.05            # torch down: the weave is horizontal
    assert to_polyline_mm(tcp[:, :2]).max() <= AMPLITUDE_MM + ZONE_MM
    # and it goes all the way round: every vertex is passed within amplitude + zone
    for v in VERTICES_MM:
        assert np.linalg.norm(tcp[:, :2] - v, axis=1).min() <= AMPLITUDE_MM + ZONE_MM


def straight_sides(t: np.ndarray, tcp: np.ndarray):
    """(direction, lateral axis, offset of the side line, mask) of every side's samples away from corners,
    the start and the end (weave ramp, speed ramps)."""
    far = np.linalg.norm(tcp[:, None, :2] - VERTICES_MM[None], axis=2).min(axis=1) > ZONE_MM + AMPLITUDE_MM + 2.0
    steady = far & (t > t[0] + 2.0) & (t < t[-1] - 1.0)
    sides = []
    for a, b in zip(VERTICES_MM, np.roll(VERTICES_MM, -1, axis=0)):
        d = (b - a) / np.linalg.norm(b - a)
        left = np.array([-d[1], d[0]])
        lateral = (tcp[:, :2] - a) @ left
        along = (tcp[:, :2] - a) @ d
        on = steady & (np.abs(lateral) < AMPLITUDE_MM + 0.5) & (along > 0) & (along < np.linalg.norm(b - a))
        sides.append((d, lateral, along, on))
    return sides


def test_on_straights_weave_amplitude_and_travel_speed_are_the_programmed_ones(box):
    t, tcp = box
    for d, lateral, along, on in straight_sides(t, tcp):
        assert on.sum() > 3000                              # > 3 s, three weave cycles, on every side
        assert (lateral[on].max() - lateral[on].min()) / 2 == pytest.approx(AMPLITUDE_MM, rel=0.03)
        # The front side is cut in two by the start/end point: fit each stretch of consecutive samples.
        stretches = np.split(np.flatnonzero(on), np.flatnonzero(np.diff(np.flatnonzero(on)) > 1) + 1)
        for k in stretches:
            if len(k) > 1000:
                speed = np.polyfit(t[k], along[k], 1)[0]
                assert speed == pytest.approx(SPEED_MM_S, rel=0.02)


def test_weave_goes_round_each_corner_without_a_step(box):
    t, tcp = box
    dt = float(np.median(np.diff(t)))
    # TCP = carrier(s) + a W(s): its speed is at most v (1 + |a| κ) + |da/dt|, with the blend's peak
    # curvature κ = 1.5 turn / length. The old sharp corner turned W in one tick: a step of ~2 A.
    kappa_max = 1.5 * (math.pi / 2) / blend_length_mm(ZONE_MM, math.pi / 2)
    bound_mm = (SPEED_MM_S * (1.0 + AMPLITUDE_MM * kappa_max) + 2 * math.pi * FREQUENCY_HZ * AMPLITUDE_MM) * dt
    step = np.linalg.norm(np.diff(tcp, axis=0), axis=1)
    near = np.linalg.norm(tcp[1:, None, :2] - VERTICES_MM[None], axis=2).min(axis=1) < ZONE_MM + AMPLITUDE_MM + 1.0
    assert near.sum() > 4 * 400                              # every corner is crossed, slowly
    assert step.max() <= 1.03 * bound_mm
    assert step[near].max() <= 1.03 * bound_mm


def test_zone_zero_stops_at_every_vertex_with_the_weave_faded_there(tmp_path):
    # The same box with motion.corner_zone_mm = 0: pre-flight (the loop's own code, dry) accepts it, and the
    # joint path through dh_fk stands still on each vertex itself (the weave faded to 0 there).
    text = (EXAMPLES / "box_fillet.toml").read_text().replace("corner_zone_mm = 2.0", "corner_zone_mm = 0.0")
    plan = preflight(parse_program(text))
    tcp = dh_fk.tcp_mm(plan.passes[0].q_rad)
    for v in VERTICES_MM:
        k = int(np.argmin(np.linalg.norm(tcp[:, :2] - v, axis=1)))
        assert np.linalg.norm(tcp[k] - [*v, Z_MM]) < 1e-3
        assert np.linalg.norm(tcp[k + 1] - tcp[k - 1]) < 1e-3        # at rest there


def test_a_corner_the_joints_cannot_follow_is_welded_slower_and_reported(tmp_path):
    # A 0.2 mm zone: the weave frame turns 90 deg over a 0.33 mm blend, too fast for the joints at 7 mm/s.
    # Pre-flight slows those blends until the joints follow; the report lists each, and the log shows it.
    zone_mm = 0.2
    program = tmp_path / "box_tight.toml"
    program.write_text((EXAMPLES / "box_fillet.toml").read_text()
                       .replace("corner_zone_mm = 2.0", f"corner_zone_mm = {zone_mm}"))
    run = run_program(tmp_path, program)
    assert run.exit_code == 0
    slowdowns = run.report["corner_slowdowns"]
    # the vertices lie 40, 100, 180 and 240 mm round the polyline from the start (less the blends' savings)
    assert [s["at_mm"] for s in slowdowns] == pytest.approx([40.0, 100.0, 180.0, 240.0], abs=0.5)
    t, q = run.setpoints()
    changes = run.arc_changes()
    weld = (t > next(tt for tt, m in changes if m == "ARC_ON")) & (t < next(tt for tt, m in changes if m == "CRATER"))
    t, tcp = t[weld], dh_fk.tcp_mm(q)[weld, :2]
    blend_mm = blend_length_mm(zone_mm, math.pi / 2)
    sides = list(zip(VERTICES_MM, np.roll(VERTICES_MM, -1, axis=0)))
    for k, slow in enumerate(slowdowns):
        v_c = slow["speed_mm_s"]
        assert TRAVEL_MIN_MM_S <= v_c < SPEED_MM_S
        vertex = VERTICES_MM[k]
        d_in = (vertex - sides[k - 1][0]) / np.linalg.norm(vertex - sides[k - 1][0])
        d_out = (sides[k][1] - vertex) / np.linalg.norm(sides[k][1] - vertex)
        # 2.5 mm before the vertex on the incoming side, 2.5 mm after it on the outgoing one: the carrier is
        # on the straights there (the blend is within 0.2 mm), the weave is across them, and beyond its 1.5 mm.
        near = np.linalg.norm(tcp - vertex, axis=1) < 5.0
        t_in = t[np.flatnonzero(near & ((tcp - vertex) @ d_in > -2.5))[0]]
        t_out = t[np.flatnonzero(near & ((tcp - vertex) @ d_out > 2.5) & (t > t_in))[0]]
        straight_mm = 2.0 * (2.5 - zone_mm)
        # at most 7 mm/s on the straights and at most v_c on the blend; at least v_c everywhere
        assert straight_mm / SPEED_MM_S + blend_mm / v_c - 0.002 <= t_out - t_in
        assert t_out - t_in <= (straight_mm + blend_mm) / v_c + 0.002
