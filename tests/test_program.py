"""Program file: every example loads; bad input is a UserError naming the key path."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from firmware_py.job import plan_passes

from canbus.errors import UserError
from firmware_py.program import load_program, parse_program
from firmware_py.transforms import pose_mm_deg

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"

MINIMAL = """
[[seam]]
points = [ { pos_mm = [450, -100, 100], rpy_deg = [180, 0, 0] },
           { pos_mm = [450, 100, 100], rpy_deg = [180, 0, 0] } ]
"""


def program(extra: str = "", seam: str = MINIMAL):
    return parse_program(extra + "\n" + seam)


@pytest.mark.parametrize("path", sorted(EXAMPLES.glob("*.toml")), ids=lambda p: p.name)
def test_every_example_loads_and_sequences(path):
    prog = load_program(path)
    assert prog.seams and prog.motion.tick_hz == 1000
    jobs = plan_passes(prog)
    assert {job.seam_index for job in jobs} == set(range(len(prog.seams)))
    for job in jobs:
        assert job.stitches[0].start_mm == 0.0
        assert job.stitches[-1].end_mm == pytest.approx(job.seam.length_mm)
        assert job.runtime(prog).sequencer.stitches == job.stitches


def test_examples_cover_every_pattern_crater_and_groove():
    progs = [load_program(p) for p in sorted(EXAMPLES.glob("*.toml"))]
    patterns = {s.weave.pattern for p in progs for s in p.seams}
    assert patterns >= {"none", "sine", "triangle", "trapezoid", "circular", "figure8", "l_type", "custom"}
    assert {p.crater.mode for p in progs} == {"time", "back_step", "ramp_down"}
    grooves = {type(s.multipass.groove).__name__ for p in progs for s in p.seams if s.multipass}
    assert grooves == {"VGroove", "Fillet"}


def test_line_380mm_is_the_papers_seam():
    prog = load_program(EXAMPLES / "line_380mm.toml")
    seam = prog.seams[0]
    assert seam.geometry().length_mm == pytest.approx(380.0) and seam.travel_speed_mm_s == 7.0
    assert prog.robot.builtin == "ninh2022" and not seam.weave.enabled


def test_stitch_time_layout():
    prog = load_program(EXAMPLES / "stitch_time.toml")
    spans = plan_passes(prog)[0].stitches
    assert [s.start_mm for s in spans] == pytest.approx([0, 87.5, 175, 262.5, 350])


def test_multipass_v_overrides():
    prog = load_program(EXAMPLES / "multipass_v.toml")
    runs = prog.passes(0)
    assert [(r.bead.layer, r.bead.index) for r in runs] == [(1, 1), (2, 1), (2, 2), (3, 1), (3, 2), (3, 3),
                                                              (4, 1), (4, 2), (4, 3)]
    root, cap = runs[0], runs[-1]
    assert (root.travel_speed_mm_s, root.arc.current_a, root.arc.voltage_v) == (4.0, 150.0, 20.0)
    assert runs[1].travel_speed_mm_s == 5.0 and runs[1].arc.current_a == 180.0
    assert cap.weave.pattern == "sine" and not runs[3].weave.enabled
    # "alternating": layer 2 right to left.
    assert [r.bead.y_mm for r in runs[1:3]] == pytest.approx([2.0, -2.0])
    assert prog.seams[0].multipass.interpass_wait_s == 5.0


def test_robot_dh_table_matches_the_builtin_arm():
    dh = """
[robot.dh]
a_m = [0.120, 0.270, 0.205, 0, 0, 0]
d_m = [0.150, 0, 0, 0.238, 0, 0.339]
alpha_deg = [-90, 0, -90, -90, 90, 0]
theta_offset_deg = [0, 90, 0, 0, 0, 0]
joint_sign = [1, -1, 1, 1, 1, 1]
[robot.tool]
tcp_mm = [0, 0, 100]
"""
    custom = program(dh).robot.build()
    builtin = program('[robot]\nbuiltin = "ninh2022"').robot.build()
    q = np.radians([10, 80, -100, 20, -90, 30])
    t_custom, t_builtin = custom.fk(q), builtin.fk(q)
    assert t_custom[:3, :3] == pytest.approx(t_builtin[:3, :3], abs=1e-12)
    # The 100 mm TCP offset lies along the flange z axis.
    assert t_custom[:3, 3] - t_builtin[:3, 3] == pytest.approx(0.1 * t_builtin[:3, 2], abs=1e-12)


def test_tool_pose_uses_the_shared_transform():
    prog = program('[robot]\nbuiltin = "ninh2022"\n[robot.tool]\ntcp_mm = [0, 0, 400]\ntcp_rpy_deg = [0, 30, 0]')
    assert prog.robot.tool_transform() == pytest.approx(pose_mm_deg([0, 0, 400], [0, 30, 0]))


def test_parse_program_accepts_a_mapping():
    doc = {"seam": [{"points": [{"pos_mm": [450, 0, 100], "rpy_deg": [180, 0, 0]},
                                {"pos_mm": [450, 50, 100], "rpy_deg": [180, 0, 0]}]}]}
    assert parse_program(doc).seams[0].geometry().length_mm == pytest.approx(50.0)


@pytest.mark.parametrize("extra, message", [
    ("[weave]\npattern = \"sine\"\namplitude_mm = -3\nfrequency_hz = 1.0",
     "weave.amplitude_mm: must be in (0, 20], got -3"),
    ("colour = \"red\"", "colour: unknown key"),
    ("[arc.crater]\nbogus = 1", "arc.crater.bogus: unknown key"),
    ("[motion]\ntick_hz = \"fast\"", "motion.tick_hz: must be an integer, got str 'fast'"),
    ("[motion]\ntick_hz = 100", "motion.tick_hz: must be in [250, 4000], got 100"),
    ("[motion]\ntick_hz = 1000.0", "motion.tick_hz: must be an integer, got float 1000.0"),
    ("[motion]\ntravel_speed_mm_s = 0", "motion.travel_speed_mm_s: must be in (0, 100], got 0"),
    ("[arc]\nignition_retries = 12", "arc.ignition_retries: must be in [0, 9], got 12"),
    ("[arc.crater]\nmode = \"fast\"", "arc.crater.mode: must be one of time|back_step|ramp_down, got 'fast'"),
    ("[arc.loss]\nmode = \"retry\"", "arc.loss.mode: must be one of abort|restart, got 'retry'"),
    ("[stitch]\nlength_mm = 30\npitch_mm = 20", "stitch.pitch_mm: must exceed length_mm 30 (a gap > 0), got 20"),
    ("[stitch]\nlength_mm = 30", "stitch: give exactly one of pitch_mm (start to start) and gap_mm"),
    ("[stitch]\nlength_mm = 30\npitch_mm = 40\nremainder = \"cut\"",
     "stitch.remainder: must be one of weld|skip|error, got 'cut'"),
    ("[stitch]\nlength_mm = 120\npitch_mm = 150\nremainder = \"error\"",      # 200 mm seam: 50 mm left
     "seam[0].stitch.remainder: \"error\", and seam[0].stitch's 120 mm stitches every 150 mm leave a 50 mm stitch at the seam end"),
    ("[multipass]\ngroove = \"v\"\nangle_deg = 60\nroot_gap_mm = 2\nbead_width_mm = 8\nlayer_height_mm = 3\n"
     "overlap = 1\nlayers = 4", "multipass.overlap: must be in [0, 1), got 1"),
    ("[multipass]\ngroove = \"v\"\nangle_deg = 60", "multipass.root_gap_mm: required for groove = \"v\""),
    ("[multipass]\ngroove = \"u\"", "multipass.groove: must be one of v|fillet, got 'u'"),
    ("[robot]\nbuiltin = \"ninh2022\"\n[robot.dh]\na_m = [0, 0, 0, 0, 0, 0]", "robot: give exactly one of"),
    ("[robot]\nbuiltin = \"puma\"", "robot.builtin: unknown arm 'puma'"),
    ("[multipass]\ngroove = \"fillet\"\nleg_mm = 8\nlayers = 2\n[[multipass.pass]]\nlayer = 3",
     "seam[0]: multipass.pass[0] (layer 3, index None) matches no bead of the 2-layer plan"),
    ("[multipass]\ngroove = \"fillet\"\nleg_mm = 8\nlayers = 2\n[[multipass.pass]]\nlayer = 2\ncolour = 1",
     "multipass.pass[0].colour: unknown key"),
    ("[robot.dh]\na_m = [0, 0, 0, 0, 0]\nd_m = [0, 0, 0, 0, 0, 0]\nalpha_deg = [0, 0, 0, 0, 0, 0]",
     "robot.dh.a_m: must be an array of 6 numbers"),
    ("[robot.dh]\na_m = [0, 0, 0, 0, 0, 0]", "robot.dh.d_m: required (6 numbers)"),
])
def test_errors_name_the_key_path(extra, message):
    with pytest.raises(UserError) as info:
        program(extra)
    assert str(info.value).startswith(message)


@pytest.mark.parametrize("seam, message", [
    ("[[seam]]\npoints = [ { pos_mm = [450, 0], rpy_deg = [180, 0, 0] } ]",
     "seam[0].points[0].pos_mm: must be an array of 3 numbers"),
    ("[[seam]]\npoints = [ { pos_mm = [450, \"a\", 0], rpy_deg = [180, 0, 0] } ]",
     "seam[0].points[0].pos_mm[1]: must be a number, got str 'a'"),
    ("[[seam]]\npoints = [ { pos_mm = [450, 0, 100], rpy_deg = [180, 0, 0] } ]",
     "seam[0].points: a seam needs at least 2 teach points, got 1"),
    ("[[seam]]\npoints = [ { pos_mm = [450, 0, 100], rpy_deg = [180, 0, 0] }, "
     "{ pos_mm = [450, 0, 100], rpy_deg = [180, 0, 0] } ]", "seam[0].points[1]: coincides with the previous point"),
    ("[[seam]]\npoints = [ { pos_mm = [450, 0, 100] } ]", "seam[0].points[0].rpy_deg: required"),
    ("[[seam]]\npoints = [ { pos_mm = [450, 0, 100], rpy_deg = [180, 0, 0] }, "
     "{ pos_mm = [450, 50, 100], rpy_deg = [180, 0, 0], via_mm = [450, 20, 100] } ]",
     "seam[0].points[1].via_mm: [450, 20, 100] is in line with the previous point and pos_mm"),
    ("[[seam]]\npoints = [ { pos_mm = [450, 0, 100], rpy_deg = [180, 0, 0] }, "
     "{ pos_mm = [450, 50, 100], rpy_deg = [180, 0, 0], via_mm = [460, 20, 9000] } ]",
     "seam[0].points[1].via_mm[2]: must be in [-5000, 5000], got 9000"),
    ("[[seam]]\nspeed = 3\npoints = []", "seam[0].speed: unknown key"),
    (MINIMAL + "weave = { pattern = \"sine\", amplitude_mm = 25, frequency_hz = 1.0 }",
     "seam[0].weave.amplitude_mm: must be in (0, 20], got 25"),
    ("", "seam: at least one [[seam]] table with points is required"),
])
def test_seam_errors_name_the_key_path(seam, message):
    with pytest.raises(UserError) as info:
        program("", seam)
    assert str(info.value).startswith(message)


def test_ramp_down_too_long_for_the_stitch_is_rejected_at_load():
    extra = "[stitch]\nlength_mm = 5\npitch_mm = 20\n[arc.crater]\nmode = \"ramp_down\"\ntime_s = 2.0"
    with pytest.raises(UserError, match=r"arc\.crater\.time_s: ramp-down needs stitches of at least"):
        program(extra)


def test_bad_toml_and_missing_file(tmp_path):
    with pytest.raises(UserError, match=r"program: not valid TOML"):
        parse_program("[motion\n")
    with pytest.raises(UserError, match=r"cannot read program file"):
        load_program(tmp_path / "nope.toml")


def test_units_are_in_key_names():
    # Every leaf key of every example ends in a unit suffix or is a known unitless key.
    import tomllib

    unitless = {"name", "builtin", "pattern", "dwell_mode", "mode", "overlap", "layers", "groove", "order",
                "ignition_retries", "max_restarts", "count", "layer", "index", "wall_side", "l_wall_side",
                "weave_phase_continuous", "tick_hz", "joint_sign", "remainder"}
    suffixes = ("_mm", "_s", "_deg", "_a", "_v", "_m_min", "_hz", "_mm_s", "_mm_s2", "_m")

    def leaves(node, path=""):
        if isinstance(node, dict):
            for k, v in node.items():
                yield from leaves(v, k)
        elif isinstance(node, list) and node and isinstance(node[0], dict):
            for item in node:
                yield from leaves(item, path)
        else:
            yield path

    for p in EXAMPLES.glob("*.toml"):
        for key in leaves(tomllib.loads(p.read_text())):
            assert key in unitless or key.endswith(suffixes), f"{p.name}: {key}"
    assert math.isclose(load_program(EXAMPLES / "weave_sine.toml").seams[0].weave.frequency_hz, 1.5)
