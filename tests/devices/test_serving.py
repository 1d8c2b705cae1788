"""The background-server helper the emulators and the station server share."""

from __future__ import annotations

import errno
import socket
import socketserver

import pytest

from screwdrive.devices.serving import BackgroundServer, PortInUseError, Served
from screwdrive.spec.errors import UserError


class Echo(socketserver.StreamRequestHandler):
    def handle(self) -> None:
        self.wfile.write(self.rfile.readline())


def _echo(port: int) -> bytes:
    with socket.create_connection(("127.0.0.1", port), timeout=2.0) as s:
        s.sendall(b"hello\n")
        return s.makefile("rb").readline()


def test_start_reports_the_bound_port_and_serves():
    srv = BackgroundServer(Echo, name="echo-test")
    try:
        assert srv.port > 0 and srv.host == "127.0.0.1"  # port 0: a free one, known before start
        srv.start()
        assert srv.running
        assert _echo(srv.port) == b"hello\n"
    finally:
        srv.stop()


def test_stop_joins_the_thread_and_frees_the_port():
    srv = BackgroundServer(Echo, name="echo-test")
    srv.start()
    port = srv.port
    srv.stop()
    assert not srv.running
    with pytest.raises(ConnectionRefusedError):
        _echo(port)
    srv.stop()  # twice is harmless
    again = BackgroundServer(Echo, port=port, name="echo-test")  # the port can be bound again at once
    again.stop()


def test_stop_before_start_does_not_hang():
    BackgroundServer(Echo, name="echo-test").stop()


def test_busy_port_is_named_in_a_user_error():
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        with pytest.raises(PortInUseError) as info:
            BackgroundServer(Echo, port=port, name="echo-test")
    exc = info.value
    assert isinstance(exc, UserError) and isinstance(exc, OSError) and exc.errno == errno.EADDRINUSE
    assert f"127.0.0.1:{port}" in str(exc) and "echo-test" in str(exc) and "in use" in str(exc)


def test_served_gives_start_stop_and_with():
    class Thing(Served):
        def __init__(self) -> None:
            self._serving = BackgroundServer(Echo, name="thing")

    with Thing() as thing:
        assert _echo(thing.port) == b"hello\n"
    assert not thing._serving.running
