"""Fixtures for hardware-in-the-loop tests over a real SocketCAN vcan0.

The tests need a kernel with vcan and an interface ``vcan0`` with mtu 72
(CAN FD). Where there is none they skip with a message saying how to get one;
the bus is never faked. Set ``WELDEMU_HIL_REQUIRED=1`` (``tools/test_all.sh``
does on CI) to turn that skip into a failure.
"""
from __future__ import annotations

import os
import shutil
from pathlib import Path

import can
import pytest

CHANNEL = "vcan0"
CANFD_MTU = 72
# pytest-timeout per HIL test, in place of the unit tests' 300 s (pyproject.toml). The longest test,
# the 380 mm line, took 375 s in the QEMU guest on a host loaded ~4x; above procs.RUN_TIMEOUT_S plus
# start-up, so a slow run still fails with procs' own message, while a hang fails with the test's
# name and the suite goes on instead of waiting for the guest timeout (test_all.sh: 3000 s).
HIL_TEST_TIMEOUT_S = 900
HOW_TO = ("run through the QEMU runner: python tools/vcan_vm.py -- python -m pytest hil_tests "
          "(or as root: ip link add dev vcan0 type vcan; ip link set vcan0 mtu 72 up)")


def _unavailable(reason: str) -> None:
    message = f"{CHANNEL} not available ({reason}): {HOW_TO}"
    if os.environ.get("WELDEMU_HIL_REQUIRED") == "1":
        pytest.fail(message, pytrace=False)
    pytest.skip(message)


def vcan_problem(channel: str = CHANNEL) -> str | None:
    """Why ``channel`` cannot carry CAN FD frames here, or None when it can."""
    mtu_file = Path("/sys/class/net") / channel / "mtu"
    if not mtu_file.is_file():
        return f"no interface {channel}"
    mtu = int(mtu_file.read_text())
    if mtu != CANFD_MTU:
        return f"{channel} has mtu {mtu}, CAN FD needs {CANFD_MTU}"
    try:
        bus = can.Bus(interface="socketcan", channel=channel, fd=True)
    except (OSError, can.CanError, AttributeError) as exc:  # AttributeError: no socket.AF_CAN
        return f"cannot open a SocketCAN FD socket: {exc}"
    bus.shutdown()
    return None


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Every test under hil_tests/ without a timeout marker of its own gets HIL_TEST_TIMEOUT_S."""
    here = Path(__file__).parent
    for item in items:
        if item.path.is_relative_to(here) and item.get_closest_marker("timeout") is None:
            item.add_marker(pytest.mark.timeout(HIL_TEST_TIMEOUT_S))


@pytest.fixture(autouse=True)
def _no_leftover_processes():
    """After each test, kill what it started and left running; a leftover fails the test that left it."""
    from procs import kill_leftovers

    yield
    killed = kill_leftovers()
    assert not killed, f"processes left running by this test: {killed}"


@pytest.fixture(scope="session")
def vcan0() -> str:
    """The name of a usable CAN FD vcan interface; skips (or fails when required) otherwise."""
    problem = vcan_problem()
    if problem is not None:
        _unavailable(problem)
    return CHANNEL


@pytest.fixture(scope="session")
def can_utils() -> None:
    """can-utils' candump and cansend on PATH."""
    missing = [tool for tool in ("candump", "cansend") if shutil.which(tool) is None]
    if missing:
        message = f"can-utils missing ({', '.join(missing)}): apt-get install can-utils"
        if os.environ.get("WELDEMU_HIL_REQUIRED") == "1":
            pytest.fail(message, pytrace=False)
        pytest.skip(message)
