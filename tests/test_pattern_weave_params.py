"""WeaveParams: program-file keys, types, ranges and messages."""
import pytest

from canbus.errors import UserError
from firmware_py.pattern.params import WeavePoint, WeaveParams

TICK_S, SPEED = 0.001, 7.0


def _validate(**kw):
    WeaveParams.from_mapping(kw).validate(TICK_S, SPEED)


def test_issue_example_message_exactly():
    with pytest.raises(UserError, match=r"^weave\.amplitude_mm: must be in \(0, 20\], got -3$"):
        _validate(pattern="sine", amplitude_mm=-3, frequency_hz=1.5)


def test_issue_example_table_is_accepted():
    p = WeaveParams.from_mapping({"pattern": "sine", "amplitude_mm": 2.0, "frequency_hz": 1.5,
                                  "dwell_left_s": 0.1, "dwell_right_s": 0.1, "dwell_mode": "weave_stop"})
    p.validate(TICK_S, SPEED)
    assert (p.amplitude_mm, p.frequency_hz, p.dwell_left_s) == (2.0, 1.5, 0.1)


def test_defaults_are_weaving_off():
    p = WeaveParams.from_mapping({})
    assert p.pattern == "none" and not p.enabled
    p.validate(TICK_S, SPEED)


@pytest.mark.parametrize("table, pattern", [
    ({"pattern": "sine", "amplitud_mm": 2}, r"^weave\.amplitud_mm: unknown key"),
    ({"pattern": "sine", "amplitude_mm": "2"}, r"^weave\.amplitude_mm: must be a number, got str"),
    ({"pattern": "sine", "amplitude_mm": True}, r"^weave\.amplitude_mm: must be a number, got bool"),
    ({"pattern": 3}, r"^weave\.pattern: must be a string"),
    ({"l_wall_vector": [0, 0]}, r"^weave\.l_wall_vector: must be an array of 3 numbers"),
    ({"points": [{"lateral_mm": 1, "stay": 2}]}, r"^weave\.points\[0\]\.stay: unknown key"),
    ({"points": [{"lateral_mm": "a"}]}, r"^weave\.points\[0\]\.lateral_mm: must be a number"),
])
def test_keys_and_types(table, pattern):
    with pytest.raises(UserError, match=pattern):
        WeaveParams.from_mapping(table)


def test_prefix_is_the_callers():
    with pytest.raises(UserError, match=r"^seam\[2\]\.weave\.frequency_hz: must be in \(0, 5\], got 6$"):
        WeaveParams.from_mapping({"pattern": "sine", "frequency_hz": 6}, prefix="seam[2].weave") \
            .validate(TICK_S, SPEED, prefix="seam[2].weave")


@pytest.mark.parametrize("kw, pattern", [
    ({"pattern": "zigzag", "frequency_hz": 1}, r"weave\.pattern: must be one of none\|sine"),
    ({"pattern": "sine", "amplitude_mm": 0, "frequency_hz": 1}, r"amplitude_mm: must be in \(0, 20\], got 0"),
    ({"pattern": "sine", "amplitude_mm": 21, "frequency_hz": 1}, r"amplitude_mm: must be in \(0, 20\], got 21"),
    ({"pattern": "sine", "frequency_hz": 0}, r"frequency_hz: must be in \(0, 5\], got 0"),
    ({"pattern": "sine", "frequency_hz": -1}, r"frequency_hz: must be in \(0, 5\], got -1"),
    ({"pattern": "sine"}, r"weave: give exactly one of frequency_hz and pitch_mm"),
    ({"pattern": "sine", "frequency_hz": 1, "pitch_mm": 3}, r"give exactly one"),
    # 7 mm/s at most 5 Hz: the pitch cannot be below 1.4 mm.
    ({"pattern": "sine", "pitch_mm": 1.0}, r"pitch_mm: must be in \[1\.4, 100\].*got 1$"),
    ({"pattern": "sine", "frequency_hz": 1, "dwell_left_s": -0.1}, r"dwell_left_s: must be in \[0, 2\], got -0.1"),
    ({"pattern": "sine", "frequency_hz": 1, "dwell_right_s": 2.5}, r"dwell_right_s: must be in \[0, 2\], got 2.5"),
    ({"pattern": "sine", "frequency_hz": 1, "dwell_left_s": 0.0004}, r"dwell_left_s: must be 0 or at least half a tick"),
    ({"pattern": "sine", "frequency_hz": 1, "dwell_mode": "stop"}, r"dwell_mode: must be one of weave_stop\|robot_stop"),
    ({"pattern": "sine", "frequency_hz": 1, "tilt_deg": 95}, r"tilt_deg: must be in \[-90, 90\], got 95"),
    ({"pattern": "sine", "frequency_hz": 1, "max_lateral_accel_mm_s2": 0}, r"max_lateral_accel_mm_s2: must be in \(0, 50000\]"),
    ({"pattern": "l_type", "frequency_hz": 1, "l_wall_mm": 30}, r"l_wall_mm: must be in \(0, 25\], got 30"),
    ({"pattern": "l_type", "frequency_hz": 1, "l_wall_vector": [0, 0, 1]}, r"l_floor_vector: give both"),
    ({"pattern": "l_type", "frequency_hz": 1, "l_angle_deg": 180}, r"l_angle_deg: must be in \(0, 180\), got 180"),
    ({"pattern": "custom", "frequency_hz": 1, "points": [{"lateral_mm": 1}]}, r"points: must hold 2 to 32 points, got 1"),
    ({"pattern": "custom", "frequency_hz": 1, "points": [{"lateral_mm": 1}, {"lateral_mm": 1}]},
     r"points\[0\]: coincides with the next point"),
])
def test_range_errors_name_field_value_and_limit(kw, pattern):
    with pytest.raises(UserError, match=pattern):
        _validate(**kw)


def test_coarse_tick_lowers_the_frequency_limit():
    # 20 samples per cycle at least: a 10 ms tick allows 5 Hz, a 50 ms tick only 1 Hz.
    with pytest.raises(UserError, match=r"frequency_hz: must be in \(0, 1\], got 2"):
        WeaveParams(pattern="sine", frequency_hz=2.0).validate(0.05, SPEED)


def test_derived_defaults():
    p = WeaveParams(pattern="figure8", amplitude_mm=4.0, frequency_hz=1.0)
    assert p.a_long_mm == 2.0                # the seed's A/2
    assert WeaveParams(pattern="l_type", amplitude_mm=3.0).wall_leg_mm == 3.0
    assert WeaveParams(pattern="sine", pitch_mm=3.5).nominal_frequency_hz(7.0) == 2.0


def test_points_parsed():
    p = WeaveParams.from_mapping({"pattern": "custom", "frequency_hz": 1,
                                  "points": [{"lateral_mm": 1, "stay_s": 0.1}, {"normal_mm": -1}]})
    assert p.points == (WeavePoint(1.0, 0.0, 0.0, 0.1), WeavePoint(0.0, 0.0, -1.0, 0.0))
    p.validate(TICK_S, SPEED)
