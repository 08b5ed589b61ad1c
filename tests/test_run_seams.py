"""Seam geometry end to end: the run's decoded log (python-can reads it, cantools decodes it) through the
independent forward kinematics of ``dh_fk``, judged against the program's own numbers."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import dh_fk
from run_log import Run, run_program
from weldemu.cli import main

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def welded_spans_mm(run: Run, seam_start_mm: np.ndarray, direction: np.ndarray) -> list[tuple[float, float]]:
    """(start, end) along the seam of every stitch: from the arc established to the crater command."""
    t, q = run.setpoints()
    along = (dh_fk.tcp_mm(q) - seam_start_mm) @ direction
    changes = run.arc_changes()
    spans = []
    for on, _ in (c for c in changes if c[1] == "ARC_ON"):
        established = next(tt for tt, s in run.of("WpsStatus") if s["Wps_ArcEstablished"] == 1 and tt > on)
        crater = next(tt for tt, m in changes if m == "CRATER" and tt > on)
        spans.append((along[np.searchsorted(t, established)], along[np.searchsorted(t, crater)]))
    return spans


def test_stitch_remainder_is_welded_at_its_length(tmp_path):
    # examples/stitch_remainder.toml: 50 mm along +y from y = -25, 30 mm stitches every 40 mm -> 0-30, 40-50.
    run = run_program(tmp_path, EXAMPLES / "stitch_remainder.toml")
    assert run.exit_code == 0 and run.report["stitches"] == 2 and run.report["skipped_stitches"] == []
    spans = welded_spans_mm(run, np.array([450.0, -25.0, 100.0]), np.array([0.0, 1.0, 0.0]))
    assert [x for span in spans for x in span] == pytest.approx([0.0, 30.0, 40.0, 50.0], abs=0.5)
    assert spans[1][1] - spans[1][0] == pytest.approx(10.0, abs=0.5)


def test_skipped_remainder_is_not_welded_and_is_reported(tmp_path):
    text = (EXAMPLES / "stitch_remainder.toml").read_text().replace('remainder = "weld"', 'remainder = "skip"')
    program = tmp_path / "skip.toml"
    program.write_text(text)
    run = run_program(tmp_path, program)
    assert run.exit_code == 0 and run.report["stitches"] == 1
    assert run.report["skipped_stitches"] == [{"seam": "remainder", "start_mm": 40.0, "length_mm": 10.0,
                                               "reason": 'seam[0].stitch.remainder = "skip"'}]
    spans = welded_spans_mm(run, np.array([450.0, -25.0, 100.0]), np.array([0.0, 1.0, 0.0]))
    assert [x for span in spans for x in span] == pytest.approx([0.0, 30.0], abs=0.5)


def test_pipe_circumference_follows_the_arcs_with_a_radial_weave(tmp_path, capsys):
    # examples/pipe_circumference.toml: circle of radius 40 mm about [430, 0, 100], two 180 deg arcs,
    # 7 mm/s, sine weave 1.5 mm at 1 Hz across the seam (radial: the torch is down, the circle horizontal).
    centre, radius_mm, speed_mm_s, amplitude_mm = np.array([430.0, 0.0, 100.0]), 40.0, 7.0, 1.5
    run = run_program(tmp_path, EXAMPLES / "pipe_circumference.toml")
    assert run.exit_code == 0 and run.report["stitches"] == 1
    t, q = run.setpoints()
    tcp = dh_fk.tcp_mm(q)
    changes = run.arc_changes()
    on = next(tt for tt, m in changes if m == "ARC_ON")
    established = next(tt for tt, s in run.of("WpsStatus") if s["Wps_ArcEstablished"] == 1 and tt > on)
    crater = next(tt for tt, m in changes if m == "CRATER")
    # Steady weld: past the weave's ramp-in and the start, before the stop; whole weave cycles (10 s).
    steady = (t > established + 3.0) & (t <= established + 13.0)
    rel = tcp[steady] - centre
    radius = np.hypot(rel[:, 0], rel[:, 1])
    assert np.abs(rel[:, 2]).max() < 0.05
    assert radius.mean() == pytest.approx(radius_mm, abs=0.1)
    assert (radius.max() - radius.min()) / 2 == pytest.approx(amplitude_mm, rel=0.05)
    assert np.sqrt(2.0) * np.std(radius) == pytest.approx(amplitude_mm, rel=0.05)    # a sine's RMS is A/sqrt 2
    angle = np.unwrap(np.arctan2(rel[:, 1], rel[:, 0]))
    angular_speed = np.polyfit(t[steady], angle, 1)[0]
    assert angular_speed * radius_mm == pytest.approx(speed_mm_s, rel=0.03)
    weld = (t >= established) & (t <= crater)
    swept = np.unwrap(np.arctan2(tcp[weld, 1] - centre[1], tcp[weld, 0] - centre[0]))
    assert swept[-1] - swept[0] == pytest.approx(2 * np.pi, abs=0.5 / radius_mm)   # the whole circumference
    # weldemu inspect measures in the seam's own frame along the arcs: every --check verdict holds
    # (weave amplitude and frequency, travel speed, centre) within docs/inspect.md's tolerances.
    assert main(["inspect", str(tmp_path / "run.log"), "--program", str(EXAMPLES / "pipe_circumference.toml"),
                 "--check", "--json"]) == 0
    verdicts = {check["name"]: check for check in json.loads(capsys.readouterr().out)["checks"]}
    assert verdicts["pass 1 weave amplitude"]["measured"] == pytest.approx(amplitude_mm, rel=0.05)
    assert verdicts["pass 1 travel speed"]["measured"] == pytest.approx(speed_mm_s, rel=0.03)
