"""Full welds over vcan0: ``weldemu nodes`` and ``weldemu run --no-nodes`` as separate processes,
judged from a ``candump -L`` capture decoded with the DBC.

Expectations come from the program's numbers: preflow and crater times × tick rate in SYNC ticks,
the stitch layout (length/pitch) and the V-groove bead count of docs/multipass.md, the joints' rated
speeds and the drives' following-error window.
"""
from __future__ import annotations

import math
import shutil
from pathlib import Path

import checks
import programs
from capture import Capture
from procs import run_program

REPO = Path(__file__).resolve().parent.parent
TICK_S = 1.0 / programs.TICK_HZ
PREFLOW_TICKS = round(programs.PREFLOW_S * programs.TICK_HZ)
CRATER_TICKS = round(programs.CRATER_S * programs.TICK_HZ)


def _assert_clean_weld(result, frames, *, stitches: int, passes: int,
                       preflow_ticks: int = PREFLOW_TICKS, crater_ticks: int = CRATER_TICKS) -> Capture:
    assert result.returncode == 0, result.output
    report = result.report
    assert (report["result"], report["fault"]) == ("ok", None)
    assert (report["stitches"], report["passes"]) == (stitches, passes)
    cap = Capture.decode(frames)
    assert not cap.rejected, f"frames the DBC rejects in a clean run: {cap.rejected[:3]}"
    checks.assert_arc_sequence(cap, stitches, preflow_ticks, crater_ticks)
    checks.assert_setpoints_continuous(cap, TICK_S)
    assert checks.assert_every_sync_answered(cap) > 0
    assert checks.assert_tracking(cap) <= checks.FOLLOWING_ERROR_WINDOW_RAD
    # emulated time = SYNC count × period: the controller's tick count is the capture's SYNC count
    assert len(cap.of("SYNC")) == report["ticks"]
    assert report["missed_feedback"] == 0 and report["rejected_frames"] == {}
    return cap


def test_line_weld(vcan0, can_utils, tmp_path):
    program = programs.write_program(tmp_path / "line.toml", seam_mm=10.0, travel_mm_s=10.0)
    result, frames, _ = run_program(vcan0, program, tmp_path)
    _assert_clean_weld(result, frames, stitches=1, passes=1)


def test_stitch_multipass_weld(vcan0, can_utils, tmp_path):
    """16 mm seam, stitches 5 mm every 11 mm → 2 per pass; one V-groove layer of 4 mm beads."""
    seam_mm, length_mm, pitch_mm = 16.0, 5.0, 11.0
    angle_deg, gap_mm, bead_mm, layer_mm, overlap = 60.0, 2.0, 4.0, 3.0, 0.5
    program = programs.write_program(tmp_path / "stitch_mp.toml", seam_mm=seam_mm, travel_mm_s=12.0, extra=f"""
[stitch]
length_mm = {length_mm:g}
pitch_mm = {pitch_mm:g}
[multipass]
groove = "v"
angle_deg = {angle_deg:g}
root_gap_mm = {gap_mm:g}
bead_width_mm = {bead_mm:g}
layer_height_mm = {layer_mm:g}
overlap = {overlap:g}
layers = 1
""")
    stitches_per_pass = math.floor((seam_mm - length_mm) / pitch_mm) + 1
    width_mm = gap_mm + 2 * layer_mm * math.tan(math.radians(angle_deg / 2))     # W_1 = G + 2·z·tan(α/2)
    passes = max(1, math.ceil((width_mm - bead_mm) / (bead_mm * (1 - overlap))) + 1)
    assert (stitches_per_pass, passes) == (2, 2)      # the program is meant to exercise both
    result, frames, _ = run_program(vcan0, program, tmp_path)
    _assert_clean_weld(result, frames, stitches=stitches_per_pass * passes, passes=passes)


def test_paper_line_380mm(vcan0, can_utils, tmp_path):
    """examples/line_380mm.toml, the paper's 380 mm line, in full.

    Run at 100 mm/s instead of the paper's 7 mm/s (the program's travel speed is
    the only change): at 7 mm/s the weld alone is 54 000 ticks, about 12 min of
    guest time at the ~13 ms a lockstep tick costs under emulation; at 100 mm/s
    it is ~4 000 ticks. Preflow 0.3 s and crater 0.4 s stay the file's.
    """
    text = (REPO / "examples" / "line_380mm.toml").read_text()
    assert "travel_speed_mm_s = 7.0" in text and "preflow_s = 0.3" in text and "time_s = 0.4" in text
    program = tmp_path / "line_380mm_fast.toml"
    program.write_text(text.replace("travel_speed_mm_s = 7.0", "travel_speed_mm_s = 100.0"))
    shutil.copy(program, tmp_path / "program_used.toml")
    result, frames, _ = run_program(vcan0, program, tmp_path)
    cap = _assert_clean_weld(result, frames, stitches=1, passes=1, preflow_ticks=300, crater_ticks=400)
    # the weld covered the whole line: ARC_ON to CRATER at 100 mm/s over 380 mm is at least 3.8 s of ticks
    changes = cap.mode_changes()
    assert cap.syncs_between(changes[2][0], changes[3][0]) >= 380.0 / 100.0 * programs.TICK_HZ
