"""``weldemu inspect --plot DIR``: the plotted series against the programs that made the captures.

Captures come from ``weldemu run`` of short programs written here.
Expectations are the programs' own numbers (weave amplitude, currents, seam
length, back-step and restart overlap, tick period), the synthetic log's
constants (tests/inspect_synthetic.py), the multipass planner's
worked example of docs/multipass.md, and the exit statuses of
docs/inspect.md; never values computed by the plotting code.
"""
from __future__ import annotations

import sys
from pathlib import Path

import can
import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
import inspect_synthetic as syn

from canbus.ids import ArcMode
from firmware_py.kinematics import builtin_robot
from firmware_py.program import load_program
from weldemu.cli import main as cli_main
from weldemu.inspect import series
from weldemu.inspect.analysis import inspect_log

AMPLITUDE_MM = 1.2
SEAM_MM = 30.0
CURRENT_A, CRATER_CURRENT_A = 180.0, 120.0
BACK_STEP_MM = 3.0
OVERLAP_MM = 2.0
TICK_S = 0.001
FIGURES = ("path.png", "offsets.png", "process.png", "seam_position.png", "timing.png")

COMMON = """
[robot]
builtin = "ninh2022"
home_deg = [0, 90, -120, 0, -120, 0]
[motion]
tick_hz = 1000
travel_speed_mm_s = 10.0
air_speed_mm_s = 100.0
accel_mm_s2 = 1000.0
approach_lift_mm = 5.0
[[seam]]
name = "s1"
points = [ {{ pos_mm = [450, -10, 100], rpy_deg = [180, 0, 0] }}, {{ pos_mm = [450, {end_y}, 100], rpy_deg = [180, 0, 0] }} ]
[arc]
current_a = {current}
voltage_v = 22
wire_feed_m_min = 6.5
preflow_s = 0.1
ignition_timeout_s = 0.5
ignition_retries = 1
burnback_s = 0.08
postflow_s = 0.1
"""
WEAVE = COMMON + """
[weave]
pattern = "sine"
amplitude_mm = {amplitude}
frequency_hz = 3.0
[arc.crater]
mode = "time"
time_s = 0.2
current_a = {crater_current}
voltage_v = 18
"""
BACK_STEP = COMMON + """
[weave]
pattern = "none"
[stitch]
length_mm = 12
pitch_mm = 20
[arc.crater]
mode = "back_step"
time_s = 0.1
current_a = {crater_current}
voltage_v = 18
back_step_mm = {back_step}
back_step_speed_mm_s = 5.0
[arc.loss]
mode = "restart"
overlap_mm = {overlap}
max_restarts = 2
"""
MULTIPASS = COMMON + """
[weave]
pattern = "none"
[multipass]
groove = "v"
angle_deg = 60
root_gap_mm = 2
bead_width_mm = 8
layer_height_mm = 3
overlap = 0.5
layers = 2
order = "left_to_right"
interpass_wait_s = 0.1
[arc.crater]
mode = "time"
time_s = 0.1
current_a = {crater_current}
voltage_v = 18
"""


def _capture(d: Path, name: str, template: str, length_mm: float, *flags: str) -> tuple[Path, Path]:
    program = d / f"{name}.toml"
    program.write_text(f'name = "{name}"\n' + template.format(
        end_y=-10 + length_mm, current=CURRENT_A, crater_current=CRATER_CURRENT_A, amplitude=AMPLITUDE_MM,
        back_step=BACK_STEP_MM, overlap=OVERLAP_MM))
    log = d / f"{name}.log"
    assert cli_main(["run", str(program), "--quiet", "--log", str(log), "--report", str(d / f"{name}.json"),
                     *flags]) == 0
    return log, program


@pytest.fixture(scope="module")
def captures(tmp_path_factory) -> dict[str, tuple[Path, Path]]:
    d = tmp_path_factory.mktemp("plot")
    return {"weave": _capture(d, "weave", WEAVE, SEAM_MM),
            # the arc is lost 0.5 s into stitch 1's weld and restarts OVERLAP_MM back
            "back_step": _capture(d, "back_step", BACK_STEP, 32.0, "--inject", "wps:arc_loss=0.5"),
            "multipass": _capture(d, "multipass", MULTIPASS, 20.0)}


def _inspect(capture: tuple[Path, Path]):
    log, program_path = capture
    program = load_program(program_path)
    return inspect_log(log, program.robot.build(), program)


@pytest.fixture(scope="module")
def weave(captures):
    return _inspect(captures["weave"])


@pytest.fixture(scope="module")
def back_step(captures):
    return _inspect(captures["back_step"])


def test_folded_weave_cycle_peaks_at_the_amplitude(weave):
    (fold,) = series.folded_weave(weave)
    assert fold.cycles >= 5
    assert fold.phase.min() >= 0.0 and fold.phase.max() < 1.0
    _, median = series.binned_median(fold.phase, fold.lateral_mm, 50)
    # +W first: the cycle starts at the upward centre crossing, peaks left, then right
    assert np.nanmax(median) == pytest.approx(AMPLITUDE_MM, abs=0.02)
    assert np.nanmin(median) == pytest.approx(-AMPLITUDE_MM, abs=0.02)
    assert np.nanargmax(median) < np.nanargmin(median)


def test_offsets_lateral_weave_and_flat_height(weave):
    (trace,) = series.offset_traces(weave)
    assert trace.lateral_mm.max() == pytest.approx(AMPLITUDE_MM, abs=0.02)
    # the program has no height offset: the normal component is FK noise only (µm)
    assert np.abs(trace.normal_mm).max() < 0.005
    assert trace.s_mm.min() >= -0.01 and trace.s_mm.max() <= SEAM_MM + 0.01


def test_axis_limits_keep_a_floor_and_a_margin():
    assert series.axis_limits(np.array([1e-4, 3e-4]), 0.1) == pytest.approx((2e-4 - 0.05, 2e-4 + 0.05))
    assert series.axis_limits(np.array([-2.0, 2.0]), 0.1) == pytest.approx((-2.2, 2.2))


def test_path_in_the_seam_plane(weave):
    view = series.plane_view(weave)
    welded = view.pass_number > 0
    assert view.u_mm[welded].min() == pytest.approx(0.0, abs=0.01)
    assert view.u_mm[welded].max() == pytest.approx(SEAM_MM, abs=0.1)
    assert view.v_mm[welded].max() == pytest.approx(AMPLITUDE_MM, abs=0.02)
    assert np.abs(view.off_plane_mm[welded]).max() < 0.01
    assert [lab.text for lab in view.stitch_labels] == ["S1"]


def test_commanded_current_is_the_programs(weave):
    ps = series.process_series(weave.data)
    assert np.all(ps.current_cmd_a[ps.command_mode == ArcMode.ARC_ON] == CURRENT_A)
    assert np.all(ps.current_cmd_a[ps.command_mode == ArcMode.CRATER] == CRATER_CURRENT_A)
    assert np.all(ps.current_cmd_a[ps.command_mode == ArcMode.OFF] == 0.0)
    # the power source's first-order lag has settled by the second half of the weld
    stitch = weave.timeline.stitches[0]
    mid = (ps.status_t_s > 0.5 * (stitch.arc_established_s + stitch.crater_s)) & (ps.status_t_s < stitch.crater_s)
    assert np.median(ps.current_a[mid]) == pytest.approx(CURRENT_A, abs=2.0)


def test_state_spans_cover_the_log(weave):
    ps = series.process_series(weave.data)
    spans = series.state_spans(ps.command_t_s, ps.command_mode, weave.data.last_t_s)
    assert [ArcMode(m).name for _, _, m in spans] == ["OFF", "GAS", "ARC_ON", "CRATER", "OFF"]
    assert sum(w for _, w, _ in spans) == pytest.approx(weave.data.last_t_s - ps.command_t_s[0])


def test_seam_position_monotone_on_a_continuous_weld(weave):
    (sp,) = series.seam_positions(weave)
    assert sp.on_program_seam
    assert np.diff(sp.s_mm).min() > -0.002       # FK noise only, never a step back
    assert sp.s_mm[sp.welding].max() - sp.s_mm[sp.welding].min() == pytest.approx(SEAM_MM, abs=0.5)


def test_seam_position_goes_back_on_back_step_and_restart(back_step):
    (sp,) = series.seam_positions(back_step)
    stitch = back_step.timeline.stitches[0]
    assert stitch.restarts == 1
    lost, restarted = stitch.runs
    at = lambda t: float(np.interp(t, sp.t_s, sp.s_mm))   # noqa: E731
    assert at(lost.arc_out_s) - at(restarted.arc_established_s) == pytest.approx(OVERLAP_MM, abs=0.05)
    for s in back_step.timeline.stitches:
        crater = (sp.t_s >= s.crater_s) & (sp.t_s <= s.command_off_s)
        assert sp.s_mm[crater].max() - at(s.command_off_s) == pytest.approx(BACK_STEP_MM, abs=0.05)
    kinds = {m.kind for m in series.markers(back_step)}
    assert kinds == {"EMCY", "arc lost"}


def test_timing_says_lockstep_on_an_emulated_log(weave):
    tm = series.timing(weave)
    assert tm.lockstep
    assert np.median(tm.sync_interval_s) == pytest.approx(TICK_S, abs=1e-9)
    assert all(np.all(np.abs(lat - TICK_S) < 1e-6) for lat in tm.answer_latency_s.values())


def test_cross_section_of_the_multipass_plan(captures):
    ins = _inspect(captures["multipass"])
    beads = series.cross_section(ins)
    # docs/multipass.md, worked example (60 deg, gap 2, bead 8, layer 3, overlap 0.5): layer 1 y 0; layer 2 y ±2
    assert [c for b in beads for c in (b.planned_y_mm, b.planned_z_mm)] == pytest.approx([0, 3, -2, 6, 2, 6])
    for b in beads:
        assert (b.measured_y_mm, b.measured_z_mm) == pytest.approx((b.planned_y_mm, b.planned_z_mm), abs=0.05)
    # the walls: root gap 2 mm, 30 deg from the vertical each, up to 1.25 x the 2 layers of 3 mm
    top_mm = 1.25 * 2 * 3.0
    half_top_mm = 1.0 + top_mm * np.tan(np.radians(30.0))
    assert [c for corner in series.groove_outline(ins) for c in corner] == pytest.approx(
        [-half_top_mm, top_mm, -1.0, 0.0, 1.0, 0.0, half_top_mm, top_mm])


def test_cli_writes_the_named_figures(captures, tmp_path, capsys):
    log, program = captures["back_step"]
    out = tmp_path / "figs"
    assert cli_main(["inspect", str(log), "--program", str(program), "--plot", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == sorted(FIGURES)
    assert all((out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for name in FIGURES)
    assert f"to {out}" in capsys.readouterr().out


def test_cli_writes_the_cross_section_for_several_passes(captures, tmp_path):
    log, program = captures["multipass"]
    assert cli_main(["inspect", str(log), "--program", str(program), "--plot", str(tmp_path)]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(FIGURES + ("cross_section.png",))


@pytest.mark.parametrize("where", ["under_a_file", "png_name"])
def test_cli_unwritable_plot_directory_is_one_line(captures, tmp_path, capsys, where):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    target = blocker / "figs" if where == "under_a_file" else tmp_path / "out.png"
    assert cli_main(["inspect", str(captures["weave"][0]), "--plot", str(target)]) == 2
    err = capsys.readouterr().err.strip()
    assert "--plot" in err and len(err.splitlines()) == 1


def test_timing_lockstep_with_a_gap_and_jitter_without(tmp_path):
    """The synthetic log (tests/inspect_synthetic.py) misses one SYNC: still lockstep, the gap two periods.
    The same frames with every tick shifted by seeded 20 µs noise are not."""
    exact, jittered = tmp_path / "exact.log", tmp_path / "jittered.log"
    syn.write_log(exact)
    rng = np.random.default_rng(7)
    shift_s = 0.0
    with can.LogReader(str(exact)) as reader, can.Logger(str(jittered)) as writer:
        for msg in reader:
            if msg.arbitration_id == 0x080:   # SYNC opens each tick: shift the whole tick
                shift_s = rng.normal(0.0, 20e-6)
            msg.timestamp += shift_s
            writer(msg)
    robot = builtin_robot("ninh2022")
    tm = series.timing(inspect_log(exact, robot))
    assert tm.lockstep and tm.period_s == pytest.approx(syn.TICK_S, abs=1e-9)
    assert np.sum(np.round(tm.sync_interval_s / syn.TICK_S) == 2) == 1
    tj = series.timing(inspect_log(jittered, robot))
    assert not tj.lockstep
    assert series.without_gaps(tj).size == tj.sync_interval_s.size - 1


def test_offsets_without_a_program_share_one_axis_per_pass(tmp_path):
    """Synthetic log: pass 1 welds y0..y0+40 (woven) and y0+45..y0+55, pass 2 y0+55..y0+65 (the legs of
    tests/inspect_synthetic.py); without --program each pass's axis starts at its first weld."""
    log = tmp_path / "synthetic.log"
    syn.write_log(log)
    traces = series.offset_traces(inspect_log(log, builtin_robot("ninh2022")))
    spans = [(t.pass_number, t.s_mm.min(), t.s_mm.max()) for t in traces]
    expected = [(1, 0.0, syn.SPEED_MM_S * (syn.CRATER[0] - syn.ARC_EST[0])), (1, 45.0, 55.0), (2, 0.0, 10.0)]
    assert [p for p, _, _ in spans] == [p for p, _, _ in expected]
    assert [x for _, lo, hi in spans for x in (lo, hi)] == pytest.approx(
        [x for _, lo, hi in expected for x in (lo, hi)], abs=0.05)
