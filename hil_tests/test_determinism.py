"""The same program twice on vcan0, on an idle guest and beside a CPU hog: the same frames.

Lockstep with external nodes on the SYNC clock (docs/hil.md, Determinism): the controller waits for
every drive's answer before its next tick, the nodes step once per SYNC at node time = SYNC count x
tick, so neither side's timers read the wall clock. The controller's ``--log`` (candump -L, emulated
timestamps) must be the same bytes. The ``candump`` capture must hold the same decoded frames (its
kernel timestamps aside) in the same order per sender and SYNC interval: between SYNC k and k + 1 the
controller's frames after SYNC k (ArcCommand, its heartbeat, the next setpoints) and the nodes'
answers to SYNC k go out from two processes at once, so only how those two interleave may differ.
The hog is ``stress-ng --cpu 2 --cpu-load 60`` inside the guest (``procs.CpuHog``; a pure-Python
duty-cycle loop where stress-ng is not installed).
"""
from __future__ import annotations

import can
import pytest

import programs
from capture import CODEC
from canbus.codec import FrameRejected
from procs import CpuHog, run_program

STITCH_LENGTH_MM, STITCH_PITCH_MM, SEAM_MM = 2.0, 4.0, 6.0      # two stitches: the arc on and off twice
REJECTED = "rejected "      # name prefix of a frame the codec rejects
# What of the report does not depend on the wall clock (wall_s, compute and lateness do).
REPORT_KEYS = ("result", "fault", "ticks", "missed_feedback", "arc_on_s", "stitches", "passes",
               "max_following_error_rad", "rejected_frames", "emulated_s", "final_state")


def _decoded(messages: list[can.Message], with_time: bool) -> list[tuple]:
    """(timestamp if ``with_time``, name, signals) per frame; a frame the codec rejects as its id and bytes."""
    out = []
    for msg in messages:
        try:
            name, signals = CODEC.decode(msg, decode_choices=False)
        except FrameRejected:
            name, signals = f"{REJECTED}0x{msg.arbitration_id:03X}", {"data": bytes(msg.data).hex()}
        out.append(((msg.timestamp,) if with_time else ()) + (name, signals))
    return out


def _per_sync_and_sender(messages: list[can.Message]) -> list[tuple]:
    """The capture decoded, as (SYNCs before the frame, its DBC sender, name, signals), sorted by the
    first two (stable: each sender's own order is kept)."""
    tagged, syncs = [], 0
    for msg, (name, signals) in zip(messages, _decoded(messages, with_time=False)):
        syncs += name == "SYNC"
        sender = "?" if name.startswith(REJECTED) else CODEC.message(name).senders[0]
        tagged.append((syncs, sender, name, signals))
    return sorted(tagged, key=lambda frame: frame[:2])


def _assert_same(what: str, idle: list, loaded: list) -> None:
    """Equal lists, else the first difference named."""
    for i, (a, b) in enumerate(zip(idle, loaded)):
        assert a == b, f"{what}: frame {i} differs: idle {a} / loaded {b}"
    assert len(idle) == len(loaded), f"{what}: {len(idle)} frames idle, {len(loaded)} loaded"


@pytest.mark.timeout(1800)      # two runs, one beside the hog (the other HIL tests: one run, 900 s)
def test_same_frames_on_an_idle_and_a_loaded_guest(vcan0, can_utils, tmp_path):
    program = programs.write_program(tmp_path / "stitch.toml", seam_mm=SEAM_MM, extra=f"""
[stitch]
length_mm = {STITCH_LENGTH_MM:g}
pitch_mm = {STITCH_PITCH_MM:g}
""")
    stitches = int((SEAM_MM - STITCH_LENGTH_MM) // STITCH_PITCH_MM) + 1
    runs = {}
    for label in ("idle", "loaded"):
        work_dir = tmp_path / label
        work_dir.mkdir()
        hog = CpuHog(work_dir) if label == "loaded" else None
        try:
            result, frames, _ = run_program(vcan0, program, work_dir)
            hog_ran = hog is None or hog.running()
        finally:
            if hog is not None:
                hog.stop()
        assert hog_ran, f"{hog.tool} ended before the run did"
        assert result.returncode == 0, result.output
        assert (result.report["result"], result.report["stitches"]) == ("ok", stitches)
        runs[label] = (result.report, frames, work_dir / "run.log")
    (idle_report, idle_capture, idle_log), (loaded_report, loaded_capture, loaded_log) = runs["idle"], runs["loaded"]
    assert {k: idle_report[k] for k in REPORT_KEYS} == {k: loaded_report[k] for k in REPORT_KEYS}
    idle_frames = list(can.LogReader(str(idle_log)))
    assert len(idle_frames) > 2 * idle_report["ticks"]      # both directions: setpoints, SYNC, answers
    _assert_same("controller log", _decoded(idle_frames, with_time=True),
                 _decoded(list(can.LogReader(str(loaded_log))), with_time=True))
    assert idle_log.read_bytes() == loaded_log.read_bytes()
    _assert_same("candump capture", _per_sync_and_sender(idle_capture), _per_sync_and_sender(loaded_capture))
