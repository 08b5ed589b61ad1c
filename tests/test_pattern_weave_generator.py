"""Per-tick generator: base-frame offsets, table vs float64, distance mode, parameter changes."""
import math

import numpy as np
import pytest

from canbus.errors import UserError
from firmware_py.pattern.params import WeaveParams
from firmware_py.pattern.sinlut import MathTrig, SineLUT
from firmware_py.pattern.weave import WeaveGenerator

TICK_S, SPEED = 0.001, 7.0
X, DOWN = np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, -1.0])
DS = SPEED * TICK_S


def _offsets(gen, ticks, tangent=X, tool_z=DOWN, ds=DS):
    return np.array([gen.step(tangent, tool_z, ds).offset_mm.copy() for _ in range(ticks)])


def test_sine_in_base_frame_with_bias_and_tilt():
    a, f, bias, tilt = 2.0, 1.0, 0.5, 30.0
    off = _offsets(WeaveGenerator(WeaveParams(pattern="sine", amplitude_mm=a, frequency_hz=f, bias_mm=bias,
                                              tilt_deg=tilt), TICK_S, SPEED, trig=MathTrig()), 1000)
    phi = 2 * math.pi * f * TICK_S * np.arange(1, 1001)
    lateral = bias + a * np.sin(phi)
    w = np.array([0.0, math.cos(math.radians(tilt)), math.sin(math.radians(tilt))])   # tilted left lifts (+z)
    assert off == pytest.approx(lateral[:, None] * w[None, :], abs=1e-9)


@pytest.mark.parametrize("pattern", ["sine", "circular", "figure8"])
def test_table_path_within_1um_of_float64_path_at_20mm(pattern):
    p = WeaveParams(pattern=pattern, amplitude_mm=20.0, frequency_hz=2.0, longitudinal_amplitude_mm=10.0)
    tool = np.array([0.3, -0.2, -1.0])
    lut = _offsets(WeaveGenerator(p, TICK_S, SPEED, trig=SineLUT()), 2000, tool_z=tool)
    ref = _offsets(WeaveGenerator(p, TICK_S, SPEED, trig=MathTrig()), 2000, tool_z=tool)
    err = np.max(np.linalg.norm(lut - ref, axis=1))
    assert 0.0 < err < 1e-3


def test_distance_mode_one_cycle_per_pitch():
    pitch = 3.5
    gen = WeaveGenerator(WeaveParams(pattern="sine", amplitude_mm=2.0, pitch_mm=pitch), TICK_S, SPEED, trig=MathTrig())
    s, rows = 0.0, []
    for k in range(3000):
        ds = DS * (0.5 + 0.5 * math.sin(k / 300.0) ** 2)        # varying carrier speed
        s += ds
        rows.append((s, gen.step(X, DOWN, ds).offset_mm[1]))
    s_arr, y = np.array(rows).T
    # The offset is a function of arc length only: A sin(2 pi s / pitch).
    assert y == pytest.approx(2.0 * np.sin(2 * math.pi * s_arr / pitch), abs=1e-9)
    assert gen.step(X, DOWN, 0.0).offset_mm[1] == pytest.approx(y[-1])   # carrier at rest: no weave motion


def test_parameter_change_applies_at_the_next_cycle_boundary():
    gen = WeaveGenerator(WeaveParams(pattern="sine", amplitude_mm=2.0, frequency_hz=2.0), TICK_S, SPEED, trig=MathTrig())
    first = _offsets(gen, 100)
    gen.request_params(WeaveParams(pattern="sine", amplitude_mm=4.0, frequency_hz=2.0))
    rest = [(gen.step(X, DOWN, DS).offset_mm[1], gen.out.cycles) for _ in range(900)]
    y = np.array([r[0] for r in rest])
    cycles = np.array([r[1] for r in rest])
    before, after = y[cycles == 0], y[cycles >= 1]
    assert np.max(np.abs(first[:, 1])) <= 2.0 and np.max(np.abs(before)) == pytest.approx(2.0, abs=1e-6)
    assert np.max(np.abs(after)) == pytest.approx(4.0, abs=1e-6)
    assert gen.params.amplitude_mm == 4.0
    # A change that cannot run is refused at once and the current one stays.
    with pytest.raises(UserError, match=r"weave\.amplitude_mm"):
        gen.request_params(WeaveParams(pattern="sine", amplitude_mm=25.0, frequency_hz=2.0))
    assert gen.params.amplitude_mm == 4.0


def test_apply_pending_switches_at_once_only_while_not_weaving():
    """Without weave there is no cycle to wait for (the torch path calls ``apply_pending`` instead of
    stepping); while weaving a change still waits for the cycle boundary."""
    idle = WeaveGenerator(WeaveParams(), TICK_S, SPEED, trig=MathTrig())
    idle.request_params(WeaveParams(pattern="sine", amplitude_mm=2.0, frequency_hz=2.0))
    assert not idle.weaving
    idle.apply_pending()
    assert idle.weaving and idle.params.amplitude_mm == 2.0
    weaving = WeaveGenerator(WeaveParams(pattern="sine", amplitude_mm=2.0, frequency_hz=2.0), TICK_S, SPEED,
                             trig=MathTrig())
    _offsets(weaving, 100)
    weaving.request_params(WeaveParams(pattern="sine", amplitude_mm=4.0, frequency_hz=2.0))
    weaving.apply_pending()
    assert weaving.params.amplitude_mm == 2.0


def test_pattern_none_is_zero_offset_and_free_travel():
    gen = WeaveGenerator(WeaveParams(), TICK_S, SPEED)
    out = gen.step(X, DOWN, DS)
    assert np.all(out.offset_mm == 0.0) and out.travel_scale == 1.0


def test_l_type_with_given_base_frame_vectors():
    p = WeaveParams(pattern="l_type", amplitude_mm=3.0, frequency_hz=1.0, l_wall_vector=(0.0, 0.2, 1.0),
                    l_floor_vector=(0.0, 1.0, 0.0))
    off = _offsets(WeaveGenerator(p, TICK_S, SPEED, trig=MathTrig()), 1000, tangent=[1.0, 0.0, 0.3])
    t = np.array([1.0, 0.0, 0.3]) / math.hypot(1.0, 0.3)
    wall = np.array([0.0, 0.2, 1.0]) - np.dot([0.0, 0.2, 1.0], t) * t     # projected normal to travel
    wall /= np.linalg.norm(wall)
    assert off[249] == pytest.approx(3.0 * wall, abs=1e-9)                # phi = pi/2 after 250 ticks
    assert np.dot(off[749], t) == pytest.approx(0.0, abs=1e-12)           # floor leg is normal to travel too


def test_peek_gives_the_start_point_without_advancing():
    gen = WeaveGenerator(WeaveParams(pattern="circular", amplitude_mm=2.0, frequency_hz=1.0), TICK_S, SPEED,
                         trig=MathTrig())
    assert gen.peek(X, DOWN) == pytest.approx([0.0, 2.0, 0.0])      # W = R cos 0 on the left
    assert gen.peek(X, DOWN) == pytest.approx([0.0, 2.0, 0.0])
    first = gen.step(X, DOWN, DS).offset_mm
    phi = 2 * math.pi * TICK_S
    assert first == pytest.approx([2.0 * math.sin(phi), 2.0 * math.cos(phi), 0.0])   # T = R sin phi along +x


def test_switching_weaving_on_from_none_is_immediate():
    gen = WeaveGenerator(WeaveParams(), TICK_S, SPEED, trig=MathTrig())
    gen.step(X, DOWN, DS)
    gen.request_params(WeaveParams(pattern="sine", amplitude_mm=1.0, frequency_hz=1.0))
    gen.step(X, DOWN, DS)
    assert gen.params.pattern == "sine"
    y = _offsets(gen, 250)[:, 1]
    assert y[-1] == pytest.approx(1.0, abs=1e-4)       # a quarter cycle later: the left peak
