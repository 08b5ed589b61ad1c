"""Console ports: loop:// through pyserial, the served loopback socket with a pyserial socket:// client."""
import socket
import time

import pytest
import serial

from canbus.errors import UserError
from firmware_py.console.port import ServedSocketPort, UrlPort, loopback_address, open_console_port


def read_all(port, want: int, limit_s: float = 2.0) -> bytes:
    data, end = b"", time.monotonic() + limit_s
    while len(data) < want and time.monotonic() < end:
        data += port.read(64)
    return data


def test_loop_url_round_trip_and_non_blocking_read():
    port = open_console_port("loop://")
    assert isinstance(port, UrlPort) and port.connected
    assert port.read(64) == b""                      # nothing waiting: returns at once
    assert port.write(b"$HELP\n") == 6
    assert read_all(port, 6) == b"$HELP\n"
    port.close()


def test_served_socket_talks_to_a_pyserial_socket_client():
    port = ServedSocketPort("socket://127.0.0.1:0")
    host, number = port.address
    assert host == "127.0.0.1" and not port.connected
    client = serial.serial_for_url(f"socket://127.0.0.1:{number}", timeout=1.0)
    second = None
    try:
        client.write(b"?$STATUS\n")
        assert read_all(port, 9) == b"?$STATUS\n" and port.connected
        assert port.write(b"ok\r\n") == 4
        assert client.read(4) == b"ok\r\n"
        second = socket.create_connection(("127.0.0.1", number), timeout=1.0)
        time.sleep(0.05)
        port.read(64)                                 # accepts and turns the second client away
        assert second.recv(100).startswith(b"error:6 console already in use")
        client.close()
        read_all(port, 1, 0.5)
        assert not port.connected
    finally:
        client.close()
        if second is not None:
            second.close()
        port.close()


@pytest.mark.parametrize("url", ["socket://0.0.0.0:5000", "socket://8.8.8.8:5000", "socket://127.0.0.1",
                                 "socket://:5000"])
def test_served_socket_refuses_non_loopback_or_incomplete_addresses(url):
    with pytest.raises(UserError):
        loopback_address(url)


def test_bad_url_is_a_user_error():
    with pytest.raises(UserError):
        open_console_port("/dev/does-not-exist-console")
