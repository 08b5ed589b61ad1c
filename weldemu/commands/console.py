"""``weldemu console PORT_OR_URL``: a small operator client for the controller's console.

Lines are edited with readline (arrow keys, history kept in
``~/.weldemu_console_history``) and sent on Enter. A line made only of
real-time characters (``?``, ``!``, ``~``) is sent as those bare bytes, with
no line end, exactly as the firmware expects them. Ctrl-C sends the
emergency stop byte (Ctrl-X, 0x18) at once, whatever is being typed;
Ctrl-D (end of input) quits. Replies are printed as they arrive (a reader
thread). Not a terminal (a script piped in): every input line is sent as
is and the client waits ``--linger`` seconds for the replies before
exiting.
"""
from __future__ import annotations

import argparse
import contextlib
import sys
import threading
import time
from pathlib import Path

import serial

from canbus.errors import UserError
from firmware_py.console.protocol import ESTOP_BYTE, REALTIME_BYTES

HELP = "operator client for the controller console (pty path or pyserial URL, e.g. socket://127.0.0.1:5000)"
HISTORY = Path.home() / ".weldemu_console_history"


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("port", help="pty path (/dev/pts/N), serial device or pyserial URL")
    parser.add_argument("--baudrate", type=int, default=115200)
    parser.add_argument("--linger", type=float, default=1.0, help="non-interactive: seconds to wait for replies")


def _reader(ser: serial.SerialBase, stop: threading.Event) -> None:
    while not stop.is_set():
        try:
            data = ser.read(ser.in_waiting or 1)
        except (serial.SerialException, OSError):
            sys.stdout.write("\n[console: connection lost]\n")
            stop.set()
            return
        if data:
            sys.stdout.write(data.decode("ascii", "replace").replace("\r\n", "\n"))
            sys.stdout.flush()


def encode_input(line: str) -> bytes:
    """What one typed line sends: bare bytes for a line of real-time characters, else the line + LF."""
    data = line.encode("ascii", "replace")
    if data and all(b in REALTIME_BYTES for b in data):
        return data
    return data + b"\n"


def main(args: argparse.Namespace) -> int:
    try:
        ser = serial.serial_for_url(args.port, baudrate=args.baudrate, timeout=0.1)
    except (serial.SerialException, ValueError) as exc:
        raise UserError(f"port: cannot open {args.port!r} ({exc})") from None
    stop = threading.Event()
    reader = threading.Thread(target=_reader, args=(ser, stop), daemon=True)
    reader.start()
    interactive = sys.stdin.isatty()
    if interactive:
        import readline

        with contextlib.suppress(OSError):
            readline.read_history_file(HISTORY)
    try:
        while not stop.is_set():
            try:
                line = input() if interactive else sys.stdin.readline()
            except KeyboardInterrupt:
                ser.write(bytes([ESTOP_BYTE]))
                sys.stdout.write("\n[console: emergency stop sent]\n")
                continue
            except EOFError:
                break
            if not interactive and not line:
                break
            ser.write(encode_input(line.rstrip("\r\n")))
        if not interactive:
            time.sleep(args.linger)
    finally:
        stop.set()
        if interactive:
            with contextlib.suppress(OSError):
                readline.write_history_file(HISTORY)
        reader.join(timeout=1.0)
        ser.close()
    return 0
