"""Output files of a command, checked before anything is sent (docs/controller.md, "Validation").

A run that welds for minutes and then cannot write its report, or that
overwrites its own log with it, loses what the user ran it for. So every
output path is checked up front: its directory exists and is writable, the
path is not a directory nor anything but a regular file (a FIFO or
``/dev/full`` would block or fail), it is none of the inputs, and no two
outputs share a file. Log formats are the ones python-can can both write and
read back (``weldemu inspect`` reads logs with ``can.LogReader``).
"""
from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path

from can.io.logger import MESSAGE_WRITERS
from can.io.player import MESSAGE_READERS

from canbus.errors import UserError

#: Log suffixes python-can writes and reads back (``.txt`` is its printer format: write-only).
LOG_SUFFIXES = tuple(sorted(set(MESSAGE_WRITERS) & set(MESSAGE_READERS)))


def check_log_suffix(flag: str, path: str) -> None:
    """``path``'s suffix must be a log format python-can writes and reads back."""
    suffix = Path(path).suffix.lower()
    if suffix not in LOG_SUFFIXES:
        raise UserError(f"{flag} {path}: cannot write a log python-can reads back with suffix {suffix or '(none)'!r}; "
                        f"use one of {', '.join(LOG_SUFFIXES)}")


def check_outputs(outputs: Mapping[str, str | None], inputs: Sequence[str | os.PathLike] = ()) -> None:
    """Each ``flag -> path`` of ``outputs`` (``None``: not given) must be writable, distinct from the
    others and from every file of ``inputs``; raises :class:`UserError` naming the flag."""
    seen: dict[str, str] = {}
    for source in inputs:
        seen[_identity(Path(source))] = "the program"
    for flag, text in outputs.items():
        if text is None:
            continue
        path = Path(text)
        if path.is_dir():
            raise UserError(f"{flag} {text}: is a directory")
        if path.exists() and not path.is_file():
            raise UserError(f"{flag} {text}: not a regular file (a device, FIFO or socket cannot take it)")
        parent = path.parent if str(path.parent) else Path(".")
        if not parent.is_dir():
            raise UserError(f"{flag} {text}: no such directory {parent}")
        if not os.access(path if path.exists() else parent, os.W_OK):
            raise UserError(f"{flag} {text}: not writable")
        key = _identity(path)
        if key in seen:
            raise UserError(f"{flag} {text}: the same file as {seen[key]}")
        seen[key] = flag


def _identity(path: Path) -> str:
    """One key per file: the resolved path (symlinks followed; also for files not there yet)."""
    return str(path.resolve())
