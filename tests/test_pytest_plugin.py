"""The weldemu pytest plugin (weldemu/pytest_plugin.py): the README's example test, found through the
installed entry point, and the fixture's view of a short run."""
from __future__ import annotations

import re
from pathlib import Path

from run_log import write_program

pytest_plugins = ["pytester"]

ROOT = Path(__file__).resolve().parents[1]


def readme_example() -> str:
    """The first python block of the README's pytest-plugin section."""
    section = ROOT.joinpath("README.md").read_text().split("## Tests of your own", 1)[1]
    return re.search(r"```python\n(.*?)```", section, re.S).group(1)


def test_the_readme_example_passes_through_the_installed_plugin(pytester):
    """In a subprocess: pytest finds weldemu_run through the pytest11 entry point, as a user's project would."""
    pytester.path.joinpath("examples").symlink_to(ROOT / "examples")
    pytester.makepyfile(test_user=readme_example())
    result = pytester.runpytest_subprocess("-p", "no:cacheprovider")
    result.assert_outcomes(passed=1)


def test_a_clean_run_is_ok_and_its_frames_decoded(weldemu_run, tmp_path):
    """A 3 mm seam at 10 mm/s with the defaults of tests/run_log.py: one stitch, every check passes."""
    run = weldemu_run(write_program(tmp_path, length_mm=3.0))
    assert run.ok and run.failed_checks == [] and run.rejected_frames == 0
    assert run.report["result"] == "ok" and run.report["stitches"] == 1
    modes = [frame.signals["ArcCmd_Mode"] for frame in run.of("ArcCommand")]
    assert modes[0] == "OFF" and "ARC_ON" in modes and modes[-1] == "OFF"
    sync_times = [frame.t_s for frame in run.of("SYNC")]
    assert sync_times[:3] == [0.0, 0.001, 0.002]        # emulated time, one SYNC a tick
    assert run.log_path.is_file()


def test_a_failing_run_is_not_ok(weldemu_run, tmp_path):
    """The power source never ignites: the run aborts, and inspection finds none of the program's one pass."""
    run = weldemu_run(write_program(tmp_path, length_mm=3.0, retries=0), "--inject", "wps:ignition_fail=9")
    assert not run.ok and run.exit_code != 0 and run.report["result"] == "aborted"
    assert run.failed_checks == ["passes: measured 0, expected 1"]
