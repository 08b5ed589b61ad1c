"""Console ports: the byte pipes the console service reads and writes, never blocking.

Three kinds, chosen by :func:`open_console_port`:

- ``pty``: a pseudo-terminal pair (``os.openpty``). The controller holds the
  master; operators open the slave path (``.path``, printed at start) with
  any serial program (``python -m serial.tools.miniterm /dev/pts/N 115200``
  or ``weldemu console``). The slave is put in raw mode and closed here, so
  the master reads EIO while nobody holds it open: that is how a
  disconnect is seen (and a reconnect, when reads work again).
- ``socket://HOST:PORT``: *served*: the controller listens on HOST:PORT,
  which must be a loopback address (127.0.0.0/8, ::1, localhost; anything
  else is refused), and the operator's pyserial client opens the same URL
  (pyserial's ``socket://`` is a client). One client at a time is *the*
  console. A new connection replaces a dead one (closed with nothing left
  to read, or reset); otherwise it is told the console is busy
  and kept open, read only for Ctrl-X, which is passed on as an E-stop (an
  E-stop is never refused for being on the wrong connection), until it
  closes (at most ``MAX_WAITING``, the oldest goes). PORT 0 picks a free port
  (``.address``). Receive buffers are small (``RECEIVE_BUFFER_BYTES``): a
  client flooding the console is held back by TCP in its own buffers, and
  the controller's side never holds more than ~0.13 s of input ahead of a
  Ctrl-X.
- any other pyserial URL or device (``/dev/ttyUSB0``, ``rfc2217://...``,
  ``loop://``), opened with ``serial.serial_for_url(timeout=0,
  write_timeout=0)`` (handlers without a file descriptor write plainly). A SerialException (adapter unplugged) is a
  disconnect; the port is reopened every ``REOPEN_S``. ``loop://`` echoes
  the console's own replies back as input: it is for port tests only.

Every port: ``read(max_bytes)`` returns at once (b"" when nothing waits or
nobody is connected), ``write(data)`` writes what fits now and returns the
count (0 when disconnected), ``connected`` says whether a peer is there and
``sessions`` counts the peers that came (a new count: a new peer, even one
that replaced the last without a gap).
"""
from __future__ import annotations

import errno
import ipaddress
import os
import select
import socket
import time
import tty
from typing import Protocol
from urllib.parse import urlsplit

import serial

from canbus.errors import UserError

BAUDRATE = 115200
REOPEN_S = 1.0
BUSY_REPLY = (b"error:6 console already in use by another client; only Ctrl-X (emergency stop) is read "
              b"from this connection\r\n")
ESTOP_PASSED_REPLY = b"[MSG:emergency stop passed to the console]\r\n"
ESTOP = b"\x18"
MAX_WAITING = 4                  # connections told "busy" kept open for their Ctrl-X (the oldest goes)
RECEIVE_BUFFER_BYTES = 4096      # the kernel doubles it: ~8 KiB, 128 ticks of input at 64 bytes a tick


class ConsolePort(Protocol):
    description: str
    sessions: int

    @property
    def connected(self) -> bool: ...

    def read(self, max_bytes: int) -> bytes: ...

    def write(self, data: bytes) -> int: ...

    def close(self) -> None: ...


class PtyPort:
    """The master side of a pseudo-terminal; ``path`` is the slave to connect to."""

    def __init__(self) -> None:
        self._master, slave = os.openpty()
        tty.setraw(slave)
        self.path = os.ttyname(slave)
        os.close(slave)
        os.set_blocking(self._master, False)
        self._connected = False
        self.sessions = 0
        self.description = f"pty {self.path}"

    @property
    def connected(self) -> bool:
        return self._connected

    def _peer(self) -> None:
        if not self._connected:
            self._connected = True
            self.sessions += 1

    def read(self, max_bytes: int) -> bytes:
        try:
            data = os.read(self._master, max_bytes)
        except BlockingIOError:
            self._peer()
            return b""
        except OSError as exc:
            if exc.errno != errno.EIO:
                raise
            self._connected = False      # no process holds the slave open
            return b""
        self._peer()
        return data

    def write(self, data: bytes) -> int:
        if not self._connected:
            return 0
        try:
            return os.write(self._master, data)
        except BlockingIOError:
            return 0
        except OSError as exc:
            if exc.errno != errno.EIO:
                raise
            self._connected = False
            return 0

    def close(self) -> None:
        os.close(self._master)


def loopback_address(url: str) -> tuple[str, int]:
    """(host, port) of ``socket://HOST:PORT``; UserError unless HOST is a loopback address."""
    parts = urlsplit(url)
    try:
        host, port = parts.hostname, parts.port
    except ValueError:
        host, port = None, None
    if not host or port is None or parts.path not in ("", "/") or parts.query:
        raise UserError(f"--console: expected socket://127.0.0.1:PORT, got {url!r}")
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except socket.gaierror as exc:
        raise UserError(f"--console: cannot resolve {host!r} ({exc.strerror})") from None
    for info in infos:
        if not ipaddress.ip_address(info[4][0]).is_loopback:
            raise UserError(f"--console: the console is served on loopback only (127.0.0.1, ::1), "
                            f"got {host!r}; tunnel it (ssh -L) to reach it from elsewhere")
    return host, port


class ServedSocketPort:
    """A TCP server on a loopback address for one pyserial ``socket://`` client at a time (module docstring)."""

    def __init__(self, url: str) -> None:
        host, port = loopback_address(url)
        family = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)[0][0]
        self._server = socket.socket(family, socket.SOCK_STREAM)
        self._server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._server.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECEIVE_BUFFER_BYTES)   # inherited
        try:
            self._server.bind((host, port))
        except OSError as exc:
            self._server.close()
            raise UserError(f"--console: cannot listen on {host}:{port} ({exc.strerror})") from None
        self._server.listen(MAX_WAITING + 1)
        self._server.setblocking(False)
        self.address = self._server.getsockname()[:2]
        self._client: socket.socket | None = None
        self._waiting: list[socket.socket] = []      # told busy; read for Ctrl-X only
        self.sessions = 0
        self.description = f"socket://{self.address[0]}:{self.address[1]} (served, loopback)"

    @property
    def connected(self) -> bool:
        return self._client is not None

    def _accept(self) -> None:
        while True:
            try:
                conn, _ = self._server.accept()
            except BlockingIOError:
                return
            conn.setblocking(False)
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            if self._client is not None and _at_end(self._client):
                self._drop()                 # a reconnect: the new connection replaces the dead one
            if self._client is None:
                self._client = conn
                self.sessions += 1
                continue
            _send_quietly(conn, BUSY_REPLY)
            self._waiting.append(conn)
            if len(self._waiting) > MAX_WAITING:
                self._waiting.pop(0).close()

    def read(self, max_bytes: int) -> bytes:
        """The client's bytes, after an ESTOP byte when a waiting connection sent Ctrl-X."""
        self._accept()
        estop = self._read_waiting(max_bytes)
        if self._client is None:
            return ESTOP if estop else b""
        try:
            data = self._client.recv(max_bytes)
        except BlockingIOError:
            data = None
        except OSError:
            data = b""
        if data == b"":
            self._drop()
        data = data or b""
        return ESTOP + data if estop else data

    def _read_waiting(self, max_bytes: int) -> bool:
        """Read every waiting connection (its bytes are dropped); True if one sent Ctrl-X."""
        estop = False
        for conn in list(self._waiting):
            try:
                data = conn.recv(max_bytes)
            except BlockingIOError:
                continue
            except OSError:
                data = b""
            if not data:
                self._waiting.remove(conn)
                conn.close()
            elif ESTOP in data:
                estop = True
                _send_quietly(conn, ESTOP_PASSED_REPLY)
        return estop

    def write(self, data: bytes) -> int:
        if self._client is None:
            return 0
        try:
            return self._client.send(data)
        except BlockingIOError:
            return 0
        except OSError:
            self._drop()
            return 0

    def _drop(self) -> None:
        assert self._client is not None
        self._client.close()
        self._client = None

    def close(self) -> None:
        for conn in self._waiting:
            conn.close()
        self._waiting.clear()
        if self._client is not None:
            self._client.close()
            self._client = None
        self._server.close()


def _at_end(conn: socket.socket) -> bool:
    """The peer has closed (or reset) and nothing is left to read."""
    try:
        return conn.recv(1, socket.MSG_PEEK) == b""
    except BlockingIOError:
        return False
    except OSError:
        return True


def _send_quietly(conn: socket.socket, data: bytes) -> None:
    try:
        conn.send(data)
    except OSError:
        pass


class UrlPort:
    """Any pyserial URL or device, opened non-blocking (see the module docstring)."""

    def __init__(self, url: str, baudrate: int = BAUDRATE) -> None:
        self.url, self.baudrate = url, baudrate
        self.description = url
        self._serial: serial.SerialBase | None = None
        self._next_open_s = 0.0
        self.sessions = 0
        try:
            self._open()
        except (serial.SerialException, ValueError) as exc:
            raise UserError(f"--console: cannot open {url!r} ({exc})") from None

    def _open(self) -> None:
        ser = serial.serial_for_url(self.url, baudrate=self.baudrate, timeout=0, write_timeout=0)
        try:
            self._fileno: int | None = ser.fileno()
        except (OSError, ValueError, AttributeError):
            # URL handlers without a descriptor (loop://, rfc2217://) time out on a zero
            # write timeout instead of writing: they get a plain write (in memory or a socket).
            self._fileno = None
            ser.write_timeout = None
        self._serial = ser
        self.sessions += 1

    @property
    def connected(self) -> bool:
        return self._serial is not None

    def _lost(self) -> None:
        assert self._serial is not None
        try:
            self._serial.close()
        except (serial.SerialException, OSError):
            pass
        self._serial = None
        self._next_open_s = time.monotonic() + REOPEN_S

    def _ensure_open(self) -> bool:
        if self._serial is None and time.monotonic() >= self._next_open_s:
            try:
                self._open()
            except (serial.SerialException, OSError):
                self._next_open_s = time.monotonic() + REOPEN_S
        return self._serial is not None

    def read(self, max_bytes: int) -> bytes:
        if not self._ensure_open():
            return b""
        assert self._serial is not None
        try:
            return self._serial.read(max_bytes)
        except (serial.SerialException, OSError):
            self._lost()
            return b""

    def write(self, data: bytes) -> int:
        ser = self._serial
        if ser is None:
            return 0
        try:
            # pyserial's non-blocking write still spins on EAGAIN: ask first.
            if self._fileno is not None and not select.select([], [self._fileno], [], 0)[1]:
                return 0
            written = ser.write(data)
        except (serial.SerialException, OSError):
            self._lost()
            return 0
        return len(data) if written is None else written

    def close(self) -> None:
        if self._serial is not None:
            self._serial.close()


def open_console_port(spec: str, baudrate: int = BAUDRATE) -> ConsolePort:
    """``pty``, ``socket://127.0.0.1:PORT`` (served) or a pyserial URL/device (UserError when it fails)."""
    if spec == "pty":
        return PtyPort()
    if spec.startswith("socket://"):
        return ServedSocketPort(spec)
    return UrlPort(spec, baudrate)
