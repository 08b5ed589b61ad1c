"""The exceptions every layer raises and the ``weldemu`` command reports (as python-can's ``can/exceptions.py``).

This module sits at the bottom of the package graph: it imports only the
standard library, so ``canbus``, ``firmware_py`` and ``weldemu`` can all
import it without a package pointing up at the command line that sits
above them (``tests/test_layers.py`` checks this).
"""
from __future__ import annotations

import signal


class UserError(Exception):
    """Bad input from the user (program, flag, pose, device).

    The message names the field or value and is printed as one line by the
    ``weldemu`` command, which then exits with status 2.
    """


class Interrupted(Exception):
    """A stop signal arrived before the loop took the signals over (``weldemu.signals``).

    The ``weldemu`` command prints it as one line and exits with status 128 + the signal's number.
    """

    def __init__(self, signum: int) -> None:
        self.signum = signum
        self.name = signal.Signals(signum).name.lower()
        super().__init__(f"interrupted by {signal.Signals(signum).name} before anything was sent")

    @property
    def exit_status(self) -> int:
        return 128 + self.signum
