"""Loading a program is total and bounded (issue 20, items 5 and 6; docs/program.md "Validation limits").

Every value that reaches a CAN signal is checked against the DBC at load
(derived ones too, naming the key to change); any file content gives a
Program or one UserError line; every positive quantity has a sanity minimum;
a program whose pre-flight would simulate too many ticks is refused.
Expected numbers come from the DBC read here with cantools, from the
documented limits and from arithmetic on the program's values.
"""
from __future__ import annotations

import copy
import json
import math
import os
import subprocess
import sys
import tomllib
from pathlib import Path

import cantools
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from canbus.codec import CellCodec
from canbus.errors import UserError
from firmware_py.job import plan_passes
from firmware_py.preflight import dry_run
from firmware_py.program import SeamMoves, _setting_keys, load_program, parse_program, pass_time_parts

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = ROOT / "examples"
DBC = cantools.database.load_file(str(ROOT / "dbc" / "weld_cell.dbc"))
ARC = DBC.get_message_by_name("ArcCommand")
MIB = 1 << 20

SEAM = """
[[seam]]
points = [ { pos_mm = [450, -100, 100], rpy_deg = [180, 0, 0] },
           { pos_mm = [450, 100, 100], rpy_deg = [180, 0, 0] } ]
"""
V_GROOVE = ("[multipass]\ngroove = \"v\"\nangle_deg = 60\nroot_gap_mm = 2\nbead_width_mm = 8\n"
            "layer_height_mm = 3\noverlap = 0.5\nlayers = 2\n")
FILLET = "[multipass]\ngroove = \"fillet\"\nleg_mm = 8\nlayers = 2\n"


def program(extra: str = "", seam: str = SEAM):
    return parse_program(extra + "\n" + seam)


def refused(extra: str, seam: str = SEAM) -> str:
    with pytest.raises(UserError) as info:
        program(extra, seam)
    return str(info.value)


def dbc_max(signal: str) -> float:
    return ARC.get_signal_by_name(signal).maximum


def line_380mm(old: str, new: str) -> str:
    text = (EXAMPLES / "line_380mm.toml").read_text()
    assert text.count(old) == 1
    return text.replace(old, new)


# ---- item 5: values that reach CAN signals, derived ones included --------------------------------

def test_a_one_digit_current_typo_is_refused_at_load_naming_the_key():
    message = str(pytest.raises(UserError, parse_program, line_380mm("current_a = 180", "current_a = 18")).value)
    crater_feed = 6.5 * 120 / 18                    # wire feed x crater current / weld current
    assert message.startswith(f"arc.current_a: 18 A gives a crater wire feed of {crater_feed:.3g} m/min")
    assert f"above the {dbc_max('ArcCmd_CraterWireFeed'):g} m/min" in message
    assert "raise arc.current_a" in message and "arc.crater.wire_feed_m_min" in message


@pytest.mark.parametrize("table, key", [
    (FILLET + "[[multipass.pass]]\nlayer = 2\ncurrent_a = 20\n", "multipass.pass[0].current_a"),
    (FILLET + "[[multipass.pass]]\nlayer = 1\n[[multipass.pass]]\nlayer = 2\nindex = 2\ncurrent_a = 20\n",
     "multipass.pass[1].current_a"),
])
def test_the_derived_crater_wire_feed_of_an_override_names_the_override(table, key):
    assert refused(table).startswith(f"{key}: 20 A gives a crater wire feed of {6.5 * 120 / 20:.3g} m/min")


def test_a_seam_level_override_is_named_with_its_seam():
    seam = SEAM + ("multipass = { groove = \"fillet\", leg_mm = 8, layers = 2, "
                   "pass = [ { layer = 2, current_a = 20 } ] }")
    assert refused("", seam).startswith("seam[0].multipass.pass[0].current_a: 20 A gives a crater wire feed")


def test_a_derived_crater_wire_feed_below_the_minimum_is_refused():
    message = refused("[arc]\ncurrent_a = 600\nwire_feed_m_min = 1\n[arc.crater]\ncurrent_a = 10")
    assert message.startswith(f"arc.current_a: 600 A gives a crater wire feed of {1 * 10 / 600:.3g} m/min")
    assert "below the 0.5 m/min minimum wire feed" in message


def test_a_given_crater_wire_feed_replaces_the_derived_one():
    prog = program("[arc]\ncurrent_a = 18\n[arc.crater]\nwire_feed_m_min = 4.0")
    assert prog.crater.crater_wire_feed_m_min(prog.arc) == 4.0


def test_the_crater_wire_feed_at_the_dbc_maximum_encodes_and_one_step_above_is_refused():
    top = dbc_max("ArcCmd_CraterWireFeed")
    current = 6.5 * 120 / top                       # the weld current that derives exactly the maximum
    prog = program(f"[arc]\ncurrent_a = {current!r}")
    arc, crater = prog.passes(0)[0].arc, prog.crater
    feed = crater.crater_wire_feed_m_min(arc)
    assert feed == pytest.approx(top)
    frame = CellCodec().encode_arc_command(2, 0, arc.current_a, arc.voltage_v, round(arc.wire_feed_m_min, 2),
                                           crater.current_a, crater.voltage_v, round(feed, 2))
    assert DBC.decode_message("ArcCommand", frame.data)["ArcCmd_CraterWireFeed"] == pytest.approx(top)
    assert "above the" in refused(f"[arc]\ncurrent_a = {current - 0.01!r}")


@pytest.mark.parametrize("table, key, signal", [
    ("arc", "current_a", "ArcCmd_Current"), ("arc", "voltage_v", "ArcCmd_Voltage"),
    ("arc", "wire_feed_m_min", "ArcCmd_WireFeed"), ("arc", "retract_wire_feed_m_min", "ArcCmd_WireFeed"),
    ("arc.crater", "current_a", "ArcCmd_CraterCurrent"), ("arc.crater", "voltage_v", "ArcCmd_CraterVoltage"),
    ("arc.crater", "wire_feed_m_min", "ArcCmd_CraterWireFeed"),
])
def test_setpoint_ranges_are_the_dbcs(table, key, signal):
    top = dbc_max(signal)

    def text(value: float) -> str:        # a crater wire feed of its own keeps the derived one out of the way
        crater = {"wire_feed_m_min": 4.0, **({key: value} if table == "arc.crater" else {})}
        arc = f"[arc]\n{key} = {value!r}\n" if table == "arc" else ""
        return arc + "[arc.crater]\n" + "".join(f"{k} = {v!r}\n" for k, v in crater.items())

    program(text(top))
    message = refused(text(top + 0.1))
    assert message.startswith(f"{table}.{key}: must be in ") and f", {top:g}], got {top + 0.1:g}" in message


def test_joint_limits_beyond_the_joint_setpoints_range_are_refused():
    sp_max_deg = math.degrees(DBC.get_message_by_name("JointSetpoints").get_signal_by_name("SP_J1").maximum)
    dh = ("[robot.dh]\na_m = [0.120, 0.270, 0.205, 0, 0, 0]\nd_m = [0.150, 0, 0, 0.238, 0, 0.339]\n"
          "alpha_deg = [-90, 0, -90, -90, 90, 0]\nlimits_deg = [[-{}, 170], [-10, 190], [-170, 170], "
          "[-190, 190], [-135, 135], [-360, 360]]\n")
    program(dh.format(math.floor(sp_max_deg)))
    message = refused(dh.format(math.ceil(sp_max_deg)))
    assert message.startswith("robot.dh.limits_deg[0]: must be in [-") and "(the JointSetpoints range)" in message
    assert f"got -{math.ceil(sp_max_deg)}" in message


# ---- item 6: the file ----------------------------------------------------------------------------

def write(tmp_path: Path, data: bytes, name: str = "p.toml") -> Path:
    path = tmp_path / name
    path.write_bytes(data)
    return path


def load_refused(path) -> str:
    with pytest.raises(UserError) as info:
        load_program(path)
    return str(info.value)


def test_latin1_text_is_named_with_its_byte_offset_and_line(tmp_path):
    data = (EXAMPLES / "line_380mm.toml").read_bytes().replace(b'name = "line"', 'name = "soudée"'.encode("latin-1"))
    offset = data.index(b"\xe9")
    line = data[:offset].count(b"\n") + 1
    column = offset - data.rfind(b"\n", 0, offset)
    assert load_refused(write(tmp_path, data)).endswith(
        f"not UTF-8: byte 0xE9 at offset {offset} (line {line}, column {column}); save the program as UTF-8")


def test_utf16_is_named_by_its_byte_order_mark_or_its_nul_bytes(tmp_path):
    text = (EXAMPLES / "line_380mm.toml").read_text()
    assert "UTF-16 text (byte-order mark FF FE)" in load_refused(write(tmp_path, text.encode("utf-16")))
    message = load_refused(write(tmp_path, text.encode("utf-16-be")))
    assert "a NUL byte at offset 0 (line 1, column 1)" in message


def test_a_utf8_byte_order_mark_is_skipped(tmp_path):
    data = b"\xef\xbb\xbf" + (EXAMPLES / "line_380mm.toml").read_bytes()
    assert load_program(write(tmp_path, data)).name == "line_380mm"


def test_nesting_is_bounded_before_tomllib_and_brackets_in_strings_and_comments_do_not_count():
    deep = "x = " + "[" * 5000 + "]" * 5000
    assert refused(deep, "").startswith("program: arrays and inline tables nested more than 32 deep (line 1, column")
    assert refused("x = " + "[" * 32 + "]" * 32) == refused("x = 1")        # 32 deep: tomllib reads it
    assert "nested more than 32 deep" in refused("x = " + "[" * 33 + "]" * 33)
    brackets = "[" * 40
    prog = program(f'name = "{brackets}"  # {brackets}\n[weave]\npattern = \'\'\'none\'\'\'  # {"{" * 40}')
    assert prog.name == brackets


def test_an_integer_of_too_many_digits_names_its_line_and_key():
    limit = sys.get_int_max_str_digits()
    message = refused("[motion]\ntick_hz = " + "1" * (limit + 700))
    assert message == (f"program: line 2, column 11: tick_hz is an integer of {limit + 700} digits, "
                       f"more than the {limit} Python reads")


@pytest.mark.parametrize("extra, message", [
    ("[motion]\ntick_hz = " + "9" * 400, "motion.tick_hz: must be an integer of magnitude at most 2^53, "
                                         "got an integer of 400 digits"),
    ("[arc]\ncurrent_a = " + "9" * 400, "arc.current_a: must be a number of magnitude at most 2^53, "
                                        "got an integer of 400 digits"),
])
def test_huge_integers_python_reads_are_refused_naming_the_key(extra, message):
    assert refused(extra) == message


def test_special_files_are_refused_without_reading_them(tmp_path):
    assert load_refused("/dev/zero").endswith("not a regular file (a character device); a program is a TOML file")
    assert load_refused(tmp_path).endswith("not a regular file (a directory); a program is a TOML file")
    fifo = tmp_path / "fifo.toml"
    os.mkfifo(fifo)       # opened non-blocking: no writer needed (the CLI test below guards against a hang)
    assert load_refused(fifo).endswith("not a regular file (a FIFO); a program is a TOML file")


def test_the_size_cap_is_one_mib(tmp_path):
    body = (SEAM + "\n").encode()
    exact = body + b"#" * (MIB - len(body) - 1) + b"\n"
    assert len(exact) == MIB and load_program(write(tmp_path, exact)).seams
    assert load_refused(write(tmp_path, exact + b"\n")) == \
        f"{tmp_path / 'p.toml'}: {MIB + 1} bytes, above the {MIB} (1 MiB) a program may have"


def test_unreadable_paths(tmp_path):
    assert load_refused(tmp_path / "nope.toml").endswith("cannot read program file (No such file or directory)")
    assert "a NUL character in the path" in load_refused(str(tmp_path / "a\0b.toml"))
    assert load_refused(str(tmp_path / "a\nb.toml")).startswith("'")       # quoted: one line


def test_keys_and_names_in_messages_stay_on_one_line():
    message = refused('"colour\\nred" = 1')
    assert message.startswith("'colour\\nred': unknown key") and "\n" not in message
    assert refused('name = "two\\nlines"').startswith("name: must be 1 to 64 printable characters on one line")
    long_value = refused(f'[arc.crater]\nmode = "{"x" * 100000}"')
    assert long_value.startswith("arc.crater.mode: must be one of") and len(long_value) < 200


# ---- item 6: sanity minimums ---------------------------------------------------------------------

@pytest.mark.parametrize("extra, seam, message", [
    ("[motion]\naccel_mm_s2 = 1e-300", SEAM, "motion.accel_mm_s2: must be at least 100 mm/s^2"),
    ("[motion]\ntravel_speed_mm_s = 1e-300", SEAM, "motion.travel_speed_mm_s: must be at least 0.5 mm/s"),
    ("[motion]\nair_speed_mm_s = 1e-300", SEAM, "motion.air_speed_mm_s: must be at least 1 mm/s"),
    ("", SEAM + "travel_speed_mm_s = 1e-300", "seam[0].travel_speed_mm_s: must be at least 0.5 mm/s"),
    (FILLET + "[[multipass.pass]]\nlayer = 1\ntravel_speed_mm_s = 1e-300", SEAM,
     "multipass.pass[0].travel_speed_mm_s: must be at least 0.5 mm/s"),
    ("[arc]\ncurrent_a = 1", SEAM, "arc.current_a: must be at least 5 A"),
    ("[arc]\nvoltage_v = 1", SEAM, "arc.voltage_v: must be at least 5 V"),
    ("[arc]\nwire_feed_m_min = 0.01", SEAM, "arc.wire_feed_m_min: must be at least 0.5 m/min"),
    ("[arc.crater]\nvoltage_v = 1", SEAM, "arc.crater.voltage_v: must be at least 5 V"),
    ("[arc.crater]\nmode = \"back_step\"\nback_step_mm = 1e-9", SEAM,
     "arc.crater.back_step_mm: must be at least 0.5 mm"),
    ("[arc.crater]\nback_step_speed_mm_s = 1e-300", SEAM, "arc.crater.back_step_speed_mm_s: must be at least 0.5 mm/s"),
    ("[stitch]\nlength_mm = 1e-9\npitch_mm = 2", SEAM, "stitch.length_mm: must be at least 1 mm"),
    ("[stitch]\nlength_mm = 10\ngap_mm = 1e-9", SEAM, "stitch.pitch_mm: must leave a gap of at least 1 mm"),
    ("[weave]\npattern = \"triangle\"\namplitude_mm = 1e-300\nfrequency_hz = 1", SEAM,
     "weave.amplitude_mm: must be at least 0.1 mm"),
    ("[weave]\npattern = \"sine\"\nfrequency_hz = 1e-300", SEAM, "weave.frequency_hz: must be at least 0.1 Hz"),
    ("[weave]\npattern = \"sine\"\nfrequency_hz = 1\nmax_lateral_accel_mm_s2 = 1e-300", SEAM,
     "weave.max_lateral_accel_mm_s2: must be at least 100 mm/s^2"),
    ("[weave]\npattern = \"l_type\"\nfrequency_hz = 1\nl_wall_mm = 1e-300", SEAM,
     "weave.l_wall_mm: must be at least 0.1 mm"),
    ("[weave]\npattern = \"l_type\"\nfrequency_hz = 1\nl_angle_deg = 1e-300", SEAM,
     "weave.l_angle_deg: must be at least 10 deg from 0 and 180"),
    (V_GROOVE.replace("bead_width_mm = 8", "bead_width_mm = 1e-9"), SEAM,
     "multipass.bead_width_mm: must be at least 1 mm"),
    (V_GROOVE.replace("layer_height_mm = 3", "layer_height_mm = 1e-9"), SEAM,
     "multipass.layer_height_mm: must be at least 0.5 mm"),
    (FILLET.replace("leg_mm = 8", "leg_mm = 1e-9"), SEAM, "multipass.leg_mm: must be at least 1 mm"),
])
def test_positive_quantities_have_sanity_minimums(extra, seam, message):
    assert refused(extra, seam).startswith(message)


def test_the_minimums_themselves_are_accepted():
    prog = program("[motion]\ntravel_speed_mm_s = 0.5\nair_speed_mm_s = 1\naccel_mm_s2 = 100\n"
                   "[arc]\ncurrent_a = 5\nvoltage_v = 5\nwire_feed_m_min = 0.5\n"
                   "[arc.crater]\ncurrent_a = 5\nvoltage_v = 5\n"
                   "[weave]\npattern = \"sine\"\namplitude_mm = 0.1\nfrequency_hz = 0.1\n"
                   "max_lateral_accel_mm_s2 = 100\n"
                   "[stitch]\nlength_mm = 1\ngap_mm = 1\n")
    (section,) = prog.seams[0].stitch.sections
    assert prog.motion.accel_mm_s2 == 100 and (section.length_mm, section.pitch_mm) == (1.0, 2.0)


def test_more_beads_in_a_layer_than_the_plan_takes_is_refused_before_planning():
    groove = V_GROOVE.replace("bead_width_mm = 8", "bead_width_mm = 1").replace("overlap = 0.5", "overlap = 0.99")
    width = 2 + 2 * 3 * math.tan(math.radians(30))        # layer 1 at z = 3 mm
    beads = math.ceil((width - 1) / (1 * 0.01)) + 1
    assert refused(groove).startswith(f"multipass.bead_width_mm: 1 mm beads at overlap 0.99 need {beads} beads "
                                      f"for the {width:g} mm width of layer 1, above 100")


# ---- item 6: bounded work --------------------------------------------------------------------------

def long_seam(length_mm: float, extra: str = "") -> str:
    # Out of reach of the arm: loading does not check reachability, only what pre-flight would simulate.
    return (f"[[seam]]\npoints = [ {{ pos_mm = [450, {-length_mm / 2}, 100], rpy_deg = [180, 0, 0] }}, "
            f"{{ pos_mm = [450, {length_mm / 2}, 100], rpy_deg = [180, 0, 0] }} ]\n{extra}")


def test_a_pass_longer_than_an_hour_of_ticks_is_refused_naming_the_speed():
    # 1700 mm at the minimum 0.5 mm/s is 3400 s of weld (accepted); 1900 mm is 3800 s, above 3.6e6 ticks at 1 kHz.
    speed = "[motion]\ntravel_speed_mm_s = 0.5"
    assert program(speed, long_seam(1700)).seams
    message = refused(speed, long_seam(1900))
    assert message.startswith("motion.travel_speed_mm_s: seam[0] pass 1 (layer 1 bead 1) would last about 38")
    assert "above the 3.6e+06 ticks a pass may take (1 h at 1 kHz); 1900 mm of weld at 0.5 mm/s take 3800 s" in message
    assert refused("", long_seam(1900, "travel_speed_mm_s = 0.5")).startswith(
        "seam[0].travel_speed_mm_s: seam[0] pass 1")
    # 8000 mm at 7 mm/s: 1143 s, 1.1e6 ticks at 1 kHz but 4.6e6 at 4 kHz.
    assert program("", long_seam(8000, "travel_speed_mm_s = 7")).seams
    assert refused("[motion]\ntick_hz = 4000", long_seam(8000, "travel_speed_mm_s = 7")).startswith(
        "seam[0].travel_speed_mm_s: seam[0] pass 1 (layer 1 bead 1) would last about 11")


def test_an_arm_without_a_closed_form_ik_may_take_a_fiftieth_of_the_ticks():
    # Pre-flight solves its general IK at every tick: 72 000 ticks a pass. 420 mm at 7 mm/s is 60 s of weld
    # (and about 3 s around it), 560 mm 80 s.
    arm = "[robot]\nbuiltin = \"manocha1994\""
    assert program(arm, long_seam(420)).seams
    message = refused(arm, long_seam(560))
    assert message.startswith("motion.travel_speed_mm_s: seam[0] pass 1 (layer 1 bead 1) would last about 8")
    assert "above the 7.2e+04 ticks a pass may take (1/50 of a closed-form arm's" in message


def test_the_built_in_arms_limits_lie_within_the_joint_setpoints_range():
    from firmware_py.kinematics import BUILTIN_ROBOTS, builtin_robot

    signal = DBC.get_message_by_name("JointSetpoints").get_signal_by_name("SP_J1")
    for name in BUILTIN_ROBOTS:
        limits = builtin_robot(name).limits
        assert (limits >= signal.minimum).all() and (limits <= signal.maximum).all(), name


def test_a_program_longer_than_four_hours_of_ticks_is_refused_naming_its_longest_seam():
    # 16 seams of 900 mm at 1 mm/s: 900 s each, 14400 s of weld in all, and the sequence around it.
    seams = "".join(long_seam(900 + (k == 5)) for k in range(16))
    assert refused("[motion]\ntravel_speed_mm_s = 1", seams).startswith(
        "seam[5]: the program's passes would last more than ")
    assert program("[motion]\ntravel_speed_mm_s = 1", "".join(long_seam(900) for _ in range(15))).seams


ZIGZAG = ("[[seam]]\npoints = [ { pos_mm = [450, -5000, 100], rpy_deg = [180, 0, 0] }, "
          "{ pos_mm = [450, 5000, 100], rpy_deg = [180, 0, 0] }, { pos_mm = [460, 5000, 100], rpy_deg = [180, 0, 0] }, "
          "{ pos_mm = [460, -5000, 100], rpy_deg = [180, 0, 0] } ]\n")


@pytest.mark.parametrize("extra, seam, message", [
    # 20010 mm of polyline, less 4 - 3.305 mm at each of its two 90 deg corners blended with the 2 mm zone
    ("[stitch]\nlength_mm = 1\npitch_mm = 2", ZIGZAG,       # ceil(20008.6 / 2) + 1 stitches at most
     "seam[0].stitch.pitch_mm: 1 mm stitches every 2 mm make about 10006 stitches along the 20008.6 mm seam, "
     "above the 10000 a seam may have"),
    ("", SEAM * 1001, "seam: 1001 [[seam]] tables, above the 1000 a program may have"),
    (FILLET + "[[multipass.pass]]\nlayer = 1\n" * 501, SEAM, "multipass.pass: 501 tables, above the 500"),
    (V_GROOVE.replace("layers = 2", "layers = 50"), SEAM,
     "multipass: the program's seams need more than 1000 passes (seam[0] "),
])
def test_counts_are_bounded(extra, seam, message):
    assert refused(extra, seam).startswith(message)


@pytest.mark.parametrize("name, change", [
    ("line_380mm.toml", None),
    ("stitch_back_step.toml", ("accel_mm_s2 = 1000.0", "accel_mm_s2 = 100.0")),
    ("weave_triangle.toml", None),
])
def test_the_tick_estimate_bounds_the_dry_run_from_above(name, change):
    text = (EXAMPLES / name).read_text()
    if change:
        text = text.replace(*change)
    prog = parse_program(text)
    job = plan_passes(prog)[0]
    moves = SeamMoves.of(job.stitches, prog.crater, prog.motion)
    parts = pass_time_parts(prog, 0, job.settings, moves, _setting_keys(prog.seams[0], job.settings.bead))
    estimate = sum(seconds for seconds, _, _ in parts) * prog.motion.tick_hz
    ticks = len(dry_run(prog, job)[1])
    assert ticks <= estimate <= 1.35 * ticks


# ---- fuzz: any content gives a Program or a UserError ---------------------------------------------

EXAMPLE_DOCS = [tomllib.loads(p.read_text()) for p in sorted(EXAMPLES.glob("*.toml"))]
EXAMPLE_BYTES = [p.read_bytes() for p in sorted(EXAMPLES.glob("*.toml"))]


def _keys(node, out: set[str]) -> set[str]:
    if isinstance(node, dict):
        for key, value in node.items():
            out.add(key)
            _keys(value, out)
    elif isinstance(node, list):
        for value in node:
            _keys(value, out)
    return out


KEYS = sorted(_keys(EXAMPLE_DOCS, set()))
SCALARS = st.one_of(st.booleans(), st.integers(-10, 5000), st.integers(-(10 ** 400), 10 ** 400),
                    st.floats(), st.sampled_from([0.0, 1e-300, -1e-300, 1e300, 0.5, 1.0, 100.0]),
                    st.text(max_size=12), st.sampled_from(["sine", "none", "l_type", "custom", "v", "fillet",
                                                           "back_step", "ramp_down", "restart", "robot_stop"]),
                    st.datetimes())
VALUES = st.recursive(SCALARS, lambda inner: st.one_of(
    st.lists(inner, max_size=4), st.dictionaries(st.one_of(st.sampled_from(KEYS), st.text(max_size=6)),
                                                 inner, max_size=4)), max_leaves=12)
FUZZ = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _nodes(node, path=()):
    yield path
    children = node.items() if isinstance(node, dict) else enumerate(node) if isinstance(node, list) else ()
    for key, value in children:
        yield from _nodes(value, path + (key,))


def loads_or_user_error(action) -> None:
    try:
        action()
    except UserError as exc:
        assert str(exc) and "\n" not in str(exc)


@FUZZ
@given(data=st.data())
def test_mutated_programs_load_or_raise_a_user_error(data):
    doc = copy.deepcopy(data.draw(st.sampled_from(EXAMPLE_DOCS)))
    for _ in range(data.draw(st.integers(1, 3))):
        path = data.draw(st.sampled_from(list(_nodes(doc))))
        if not path:
            continue
        parent = doc
        for key in path[:-1]:
            parent = parent[key]
        if data.draw(st.booleans()) or not isinstance(parent, dict):
            parent[path[-1]] = data.draw(VALUES)
        else:
            del parent[path[-1]]
    loads_or_user_error(lambda: parse_program(doc))


@FUZZ
@given(fragments=st.lists(st.sampled_from(["[", "]", "{", "}", "[[seam]]\n", "points = ", "pos_mm", "rpy_deg",
                                           " = ", ", ", "\n", '"', "'''", "#", "1", "-2.5e3", "1" * 5000, "nan",
                                           "[motion]\n", "[weave]\n", "pattern", "\\", "\x00", "é", "true"]),
                          max_size=60))
def test_random_toml_text_loads_or_raises_a_user_error(fragments):
    loads_or_user_error(lambda: parse_program("".join(fragments)))


@FUZZ
@given(base=st.sampled_from(EXAMPLE_BYTES), at=st.integers(0, 3000), junk=st.binary(max_size=64),
       cut=st.booleans())
def test_random_bytes_load_or_raise_a_user_error(tmp_path_factory, base, at, junk, cut):
    at = min(at, len(base))
    path = tmp_path_factory.mktemp("fuzz") / "p.toml"
    path.write_bytes(base[:at] + junk + (b"" if cut else base[at:]))
    loads_or_user_error(lambda: load_program(path))


# ---- the command line: exit 2 and one stderr line, never a traceback, never a hang ------------------

_CLI_CASES = {
    "typo": ("p.toml", line_380mm("current_a = 180", "current_a = 18").encode(), "arc.current_a: 18 A gives"),
    "latin1": ("p.toml", line_380mm('name = "line"', 'name = "soudée"').encode("latin-1"), "not UTF-8: byte 0xE9"),
    "utf16": ("p.toml", (EXAMPLES / "line_380mm.toml").read_text().encode("utf-16"), "UTF-16 text"),
    "nested": ("p.toml", ("x = " + "[" * 5000 + "]" * 5000).encode(), "nested more than 32 deep"),
    "bigint": ("p.toml", line_380mm("tick_hz = 1000", "tick_hz = " + "1" * 5000).encode(),
               "tick_hz is an integer of 5000 digits"),
    "accel": ("p.toml", line_380mm("accel_mm_s2 = 1000.0", "accel_mm_s2 = 1e-300").encode(), "motion.accel_mm_s2"),
    "travel": ("p.toml", line_380mm("travel_speed_mm_s = 7.0", "travel_speed_mm_s = 1e-300").encode(),
               "motion.travel_speed_mm_s"),
    "air": ("p.toml", line_380mm("air_speed_mm_s = 150.0", "air_speed_mm_s = 1e-300").encode(),
            "motion.air_speed_mm_s"),
    "bead": ("p.toml", (EXAMPLES / "multipass_v.toml").read_text().replace(
        "bead_width_mm = 8", "bead_width_mm = 1e-9").encode(), "multipass.bead_width_mm"),
    "dev_zero": ("/dev/zero", None, "not a regular file (a character device)"),
    "fifo": ("fifo.toml", None, "not a regular file (a FIFO)"),
}

# One interpreter for every case (each would otherwise pay the start-up), calling the CLI's main();
# the timeout turns a hang (a FIFO or /dev/zero read, a pre-flight of days) into a failure.
_DRIVER = """
import contextlib, io, json, sys, traceback
from weldemu.cli import main
results = {}
for name, argv in json.loads(sys.argv[1]).items():
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        try:
            status = main(argv)
        except BaseException:
            status = None
            traceback.print_exc(file=err)
    results[name] = [status, err.getvalue()]
print(json.dumps(results))
"""


@pytest.fixture(scope="module")
def cli_results(tmp_path_factory):
    folder = tmp_path_factory.mktemp("cli")
    runs = {}
    for name, (file_name, data, _) in _CLI_CASES.items():
        path = Path(file_name) if file_name.startswith("/") else folder / f"{name}-{file_name}"
        if name == "fifo":
            os.mkfifo(path)
        elif data is not None:
            path.write_bytes(data)
        runs[name] = ["run", str(path), "--quiet"]
    runs["multipass"] = ["multipass", "--angle-deg", "60", "--root-gap-mm", "2", "--bead-width-mm", "1e-9",
                         "--layer-height-mm", "3", "--overlap", "0.5", "--layers", "4"]
    done = subprocess.run([sys.executable, "-c", _DRIVER, json.dumps(runs)], capture_output=True, text=True,
                          timeout=300, cwd=ROOT)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout)


@pytest.mark.parametrize("name", [*_CLI_CASES, "multipass"])
def test_the_cli_exits_2_with_one_line_naming_the_problem(cli_results, name):
    status, stderr = cli_results[name]
    expected = _CLI_CASES[name][2] if name in _CLI_CASES else "--bead-width-mm: must be at least 1 mm, got 1e-09"
    assert status == 2 and "Traceback" not in stderr
    assert stderr.count("\n") == 1 and stderr.endswith("\n") and expected in stderr


def test_the_weldemu_command_itself(tmp_path):
    path = write(tmp_path, line_380mm("current_a = 180", "current_a = 18").encode())
    done = subprocess.run([sys.executable, "-m", "weldemu", "run", str(path), "--quiet"], capture_output=True,
                          text=True, timeout=120, cwd=ROOT)
    assert done.returncode == 2 and done.stdout == ""
    assert done.stderr.splitlines() == [done.stderr.strip()]
    assert done.stderr.startswith("weldemu run: error: arc.current_a: 18 A gives a crater wire feed of 43.3 m/min")
