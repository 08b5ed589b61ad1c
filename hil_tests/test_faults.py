"""Faults across process boundaries on vcan0, judged from candump captures and the run report.

Every fault must end with the arc off: an ArcCommand OFF from the controller, or (controller
dead) the power source's own watchdog.
"""
from __future__ import annotations

import os
import signal
import time

import numpy as np
import pytest

import programs
from canbus.ids import JOINT_COUNT, Status
from capture import Capture
from firmware_py.kinematics import builtin_robot
from procs import DEAD_MASTER_MS, LOCKSTEP_NODE_FLAGS, POLL_MS, Controller, WeldWatch, run_program, start_session

EXIT_ABORTED = 3
WELD_TICKS_BEFORE_FAULT = 200          # ~2 mm into the seam at 10 mm/s
# Guest scheduling allowance on wall-clock bounds (a TCG guest on a shared host stalls processes for
# hundreds of ms; see docs/hil.md). Only used where a bound is on wall-clock time.
SCHEDULING_SLACK_S = 0.5


def _arc_out_at_end(cap: Capture) -> None:
    _, last_mode = cap.arc_modes()[-1]
    assert last_mode == "OFF"
    last_state = cap.wps()[-1]
    assert last_state[0].signals["Wps_ArcEstablished"] == 0 and last_state[0].signals["Wps_Current"] == 0


@pytest.mark.parametrize("failures, ok", [(programs.IGNITION_RETRIES + 1, False), (programs.IGNITION_RETRIES, True)],
                         ids=["abort_after_retries", "success_on_last_retry"])
def test_ignition_failures(vcan0, can_utils, tmp_path, failures, ok):
    program = programs.write_program(tmp_path / "line.toml", seam_mm=4.0)
    result, frames, _ = run_program(vcan0, program, tmp_path,
                                    node_groups=[{"inject": [f"wps:ignition_fail={failures}"]}])
    cap = Capture.decode(frames)
    attempts = [m for _, m in cap.mode_changes()].count("ARC_ON")
    ignitions = sum(1 for (_, a, _), (_, b, _) in zip(cap.wps(), cap.wps()[1:]) if b == "IGNITION" and a != b)
    if ok:
        assert result.returncode == 0, result.output
        assert (result.report["result"], result.report["stitches"]) == ("ok", 1)
        assert attempts == ignitions == failures + 1
        assert [m for _, m in cap.mode_changes()][-2:] == ["CRATER", "OFF"]
    else:
        assert result.returncode == EXIT_ABORTED, result.output
        assert result.report["fault"].startswith("ignition_failed")
        assert attempts == ignitions == programs.IGNITION_RETRIES + 1
        assert not any(state == "WELD" for _, state, _ in cap.wps())
    _arc_out_at_end(cap)


def _tcp_y_mm(q_rad: np.ndarray) -> float:
    return float(builtin_robot("ninh2022").fk(q_rad)[1, 3] * 1e3)


def test_arc_loss_restart_with_overlap(vcan0, can_utils, tmp_path):
    """``wps:arc_loss=T`` (T s after the arc is established) with ``[arc.loss] mode = "restart"``:
    stop, back up by overlap_mm (never before the seam start), re-ignite. The loss time is relative to
    the weld, 0.15 s of node time: on the SYNC clock 150 ticks, about 1.5 mm into the 4 mm seam. The
    expected restart point is computed from the loss point read off the capture; the 0.1 mm overlap is
    10 ticks of travel, so it is the overlap, not the clamp at the seam start, that is checked."""
    overlap_mm, seam_mm = 0.1, 4.0
    program = programs.write_program(tmp_path / "line.toml", seam_mm=seam_mm, extra=f"""
[arc.loss]
mode = "restart"
overlap_mm = {overlap_mm:g}
max_restarts = 1
""")
    result, frames, _ = run_program(vcan0, program, tmp_path, node_groups=[{"inject": ["wps:arc_loss=0.15"]}])
    assert result.returncode == 0, result.output
    assert (result.report["result"], result.report["stitches"]) == ("ok", 1)
    cap = Capture.decode(frames)
    assert any(fault == "ARC_LOST" for _, _, fault in cap.wps())
    modes = [m for _, m in cap.mode_changes()]
    assert modes.count("ARC_ON") == 2 and modes[-2:] == ["CRATER", "OFF"]
    # Path from the setpoints: where the torch was when the loss was reported, and the re-ignition point.
    lost_index = next(f.index for f, _, fault in cap.wps() if fault == "ARC_LOST")
    arc_on = [f for f, m in cap.mode_changes() if m == "ARC_ON"]
    sps = cap.of("JointSetpoints")
    y = np.array([_tcp_y_mm(np.array([f.signals[f"SP_J{j}"] for j in range(1, JOINT_COUNT + 1)])) for f in sps])
    index = np.array([f.index for f in sps])
    at_loss_mm = y[index < lost_index][-1]
    reignite_mm = y[index < arc_on[1].index][-1]
    seam_start_mm = -seam_mm / 2
    assert seam_start_mm < at_loss_mm < -seam_start_mm     # the loss came mid-seam, after some welding
    # The restart point is the loss point less the overlap, never before the seam start (docs/stitch.md);
    # the tolerance covers the one tick between the report and the controller seeing it (10 um at 10 mm/s).
    expected_mm = max(seam_start_mm, at_loss_mm - overlap_mm)
    assert reignite_mm == pytest.approx(expected_mm, abs=0.02)


def _assert_arc_off_after(cap: Capture, index: int) -> None:
    """An ArcCommand OFF follows capture position ``index``, and no ARC_ON/CRATER after it."""
    after = [(f, m) for f, m in cap.arc_modes() if f.index > index]
    first_off = next(i for i, (_, m) in enumerate(after) if m == "OFF")
    assert all(m == "OFF" for _, m in after[first_off:])


def test_drive_process_killed(vcan0, can_utils, tmp_path):
    """drive3 in its own ``weldemu nodes --only drive3``, SIGKILLed mid-weld: heartbeat loss → stop, arc off."""
    program = programs.write_program(tmp_path / "line.toml", seam_mm=6.0)
    others = [f"drive{j}" for j in range(1, JOINT_COUNT + 1) if j != 3] + ["wps"]
    session = start_session(vcan0, tmp_path, [{"only": others, "tag": "others"}, {"only": ["drive3"], "tag": "drive3"}])
    watch = WeldWatch(vcan0)
    try:
        ctrl = Controller(program, vcan0, tmp_path)
        watch.wait_weld_ticks(WELD_TICKS_BEFORE_FAULT, ctrl)
        session.nodes[1].kill()
        result = ctrl.wait()
    finally:
        watch.close()
        frames = session.finish()
    assert result.returncode == EXIT_ABORTED, result.output
    # Lost either way: ten unanswered SYNCs or a stale heartbeat, whichever the controller sees first.
    assert result.report["fault"].startswith(("heartbeat_lost: Drive3", "feedback_lost: Drive3"))
    cap = Capture.decode(frames)
    last_drive3 = max(f.index for f in cap.frames if f.name in ("DriveFeedback3", "Heartbeat_Drive3"))
    _assert_arc_off_after(cap, last_drive3)
    # the surviving drives were brought to a quick stop (CiA 402 quick-stop bit 5 is active low)
    for j in (1, 2, 4, 5, 6):
        words = [int(f.signals[f"DF{j}_Statusword"]) for f in cap.of(f"DriveFeedback{j}") if f.index > last_drive3]
        assert any(not w & Status.QUICK_STOP for w in words), f"Drive{j} never in quick stop"
    states = [state for f, state, _ in cap.wps() if f.index > last_drive3]
    assert "WELD" not in states[-3:] and cap.wps()[-1][0].signals["Wps_ArcEstablished"] == 0


def test_controller_process_killed(vcan0, can_utils, tmp_path):
    """SIGKILL of ``weldemu run`` mid-weld: the nodes, on the SYNC clock, hold their time until no SYNC
    has come for the dead-master limit (wall clock), then run on the wall clock from the last SYNC, and
    the WPS watchdog puts the arc out (FAULT/WATCHDOG, 0 A): no earlier than the limit after the last
    SYNC in the capture, and within limit + watchdog + poll period (+ the guest scheduling allowance)."""
    watchdog_ms = 20.0
    program = programs.write_program(tmp_path / "line.toml", seam_mm=6.0)
    session = start_session(vcan0, tmp_path, [{"flags": (*LOCKSTEP_NODE_FLAGS, "--watchdog-ms", f"{watchdog_ms:g}")}])
    watch = WeldWatch(vcan0)
    try:
        ctrl = Controller(program, vcan0, tmp_path)
        watch.wait_weld_ticks(WELD_TICKS_BEFORE_FAULT, ctrl)
        ctrl.proc.kill()
        ctrl.proc.wait()
        time.sleep((DEAD_MASTER_MS + watchdog_ms) * 1e-3 + 2.0)
    finally:
        watch.close()
        frames = session.finish()
    cap = Capture.decode(frames)
    last_arc = cap.of("ArcCommand")[-1]
    assert int(last_arc.signals["ArcCmd_Mode"]) == 2       # it died with the arc commanded on
    after = [(f, state, fault) for f, state, fault in cap.wps() if f.index > last_arc.index]
    tripped = next(i for i, (_, state, _) in enumerate(after) if state == "FAULT")
    frame, _, fault = after[tripped]
    assert fault == "WATCHDOG" and frame.signals["Wps_Current"] == 0 and frame.signals["Wps_ArcEstablished"] == 0
    assert all(state == "WELD" for _, state, _ in after[:tripped])      # the arc burned until the watchdog
    delay_s = frame.t_s - cap.of("SYNC")[-1].t_s
    assert DEAD_MASTER_MS * 1e-3 <= delay_s <= (DEAD_MASTER_MS + watchdog_ms + POLL_MS) * 1e-3 + SCHEDULING_SLACK_S
    assert any(f.signals["EMCY_ErrorCode"] == 0xFF14 for f in cap.of("EMCY_Wps") if f.index > last_arc.index)
    assert all(state == "FAULT" for _, state, _ in after[tripped:])


def test_estop_sigint(vcan0, can_utils, tmp_path):
    """SIGINT to ``weldemu run`` mid-weld: ArcCommand OFF within the next tick, exit 3, fault "sigint"."""
    program = programs.write_program(tmp_path / "line.toml", seam_mm=6.0)
    session = start_session(vcan0, tmp_path)
    watch = WeldWatch(vcan0)
    try:
        ctrl = Controller(program, vcan0, tmp_path)
        watch.wait_weld_ticks(WELD_TICKS_BEFORE_FAULT, ctrl)
        sent_at = time.time()            # candump stamps frames with CLOCK_REALTIME too
        os.kill(ctrl.proc.pid, signal.SIGINT)
        result = ctrl.wait()
    finally:
        watch.close()
        frames = session.finish()
    assert result.returncode == EXIT_ABORTED, result.output
    assert result.report["fault"] == "sigint"
    cap = Capture.decode(frames)
    later = [(f, m) for f, m in cap.arc_modes() if f.t_s >= sent_at]
    first_off = next(f for f, m in later if m == "OFF")
    assert all(m in ("ARC_ON", "OFF") for _, m in later)
    syncs = [f for f in cap.of("SYNC") if f.t_s >= sent_at and f.index < first_off.index]
    assert len(syncs) <= 2, "OFF later than the tick after the signal"
    _assert_arc_off_after(cap, first_off.index - 1)
    _arc_out_at_end(cap)
