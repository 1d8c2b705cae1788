"""Run a ``socketserver`` server on a background thread: bind, report the port, stop cleanly.

The loopback emulators (MiR REST, UR dashboard) and the workstation's server all serve the same
way: bind when built (so the port is known before anything connects, and port 0 picks a free
one), serve on a daemon thread (a forgotten stop never keeps the process alive), and stop by
shutting the loop down, closing the socket and joining the thread. :class:`BackgroundServer`
does that once; :class:`Served` gives an owner of one the usual ``start``/``stop``/``with``.
:class:`PooledServer` is the variant for a server facing a network it does not control: at most a
fixed number of connections are served at once, and one beyond them is refused (after waiting
briefly for a worker to come free) instead of costing a thread.
"""

from __future__ import annotations

import errno
import logging
import socket
import socketserver
import threading
from collections.abc import Callable
from typing import Any, Self

from screwdrive.spec.errors import UserError

log = logging.getLogger(__name__)
ServerFactory = Callable[[tuple[str, int], type[socketserver.BaseRequestHandler]], socketserver.TCPServer]


class PortInUseError(UserError, OSError):
    """The address is taken, most often by another emulator or ``station serve`` still running.

    Also an ``OSError`` (errno ``EADDRINUSE``), so code that caught the bind failure before
    keeps catching it."""

    def __init__(self, name: str, host: str, port: int) -> None:
        super().__init__(f"{name}: cannot listen on {host}:{port}: the port is already in use")
        self.errno = errno.EADDRINUSE
        self.name, self.host, self.port = name, host, port


class ThreadingServer(socketserver.ThreadingTCPServer):
    """One daemon thread per connection; rebinding a port left in TIME_WAIT by the last run is
    allowed (on Linux that still refuses a port something is listening on)."""

    allow_reuse_address = True
    daemon_threads = True


class PooledServer(ThreadingServer):
    """:class:`ThreadingServer` with at most ``max_workers`` connections served at once.

    A connection beyond them waits up to ``queue_s`` for a worker to come free (on the accept
    loop: the kernel's backlog holds the ones behind it); then it is logged, handed to
    ``on_refuse(sock, peer)`` (to tell the peer why, in its own protocol) and closed. Without the
    bound, every connection a peer opens and leaves open costs a thread for as long as it lasts."""

    def __init__(self, address: tuple[str, int], handler: type[socketserver.BaseRequestHandler], *,
                 max_workers: int, queue_s: float = 0.5, name: str = "server",
                 on_refuse: Callable[[socket.socket, str], None] | None = None) -> None:
        if max_workers < 1:
            raise ValueError(f"{name}: max_workers must be at least 1, not {max_workers}")
        super().__init__(address, handler)
        self.max_workers, self.queue_s, self.name, self.on_refuse = max_workers, queue_s, name, on_refuse
        self._slots = threading.BoundedSemaphore(max_workers)
        self.refused_connections = 0

    def process_request(self, request: Any, client_address: Any) -> None:
        if not self._slots.acquire(timeout=self.queue_s):
            peer = f"{client_address[0]}:{client_address[1]}"
            self.refused_connections += 1
            log.warning("%s: refused a connection from %s: all %d workers busy for %g s", self.name, peer,
                        self.max_workers, self.queue_s)
            try:
                if self.on_refuse is not None:
                    self.on_refuse(request, peer)
            finally:
                self.shutdown_request(request)
            return
        try:
            super().process_request(request, client_address)
        except BaseException:
            self._slots.release()  # the worker never started: its slot is free again
            raise

    def process_request_thread(self, request: Any, client_address: Any) -> None:
        try:
            super().process_request_thread(request, client_address)
        finally:
            self._slots.release()


class BackgroundServer:
    """One bound ``server_class((host, port), handler)``, served on a daemon thread named ``name``.

    ``server_class`` is any callable of those two arguments: a server class, or a
    ``functools.partial`` of :class:`PooledServer` with its bounds."""

    def __init__(self, handler: type[socketserver.BaseRequestHandler], host: str = "127.0.0.1", port: int = 0, *,
                 name: str, server_class: ServerFactory = ThreadingServer,
                 poll_interval_s: float = 0.1) -> None:
        self.name, self.poll_interval_s = name, poll_interval_s
        try:
            self.server = server_class((host, port), handler)
        except OSError as exc:
            if exc.errno == errno.EADDRINUSE:
                raise PortInUseError(name, host, port) from exc
            raise
        self._thread: threading.Thread | None = None

    @property
    def host(self) -> str:
        return str(self.server.server_address[0])

    @property
    def port(self) -> int:
        """The bound port: the one asked for, or the free one picked for port 0."""
        return int(self.server.server_address[1])

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def start(self) -> None:
        """Serve on the background thread (a second call while serving does nothing)."""
        if self._thread is not None:
            return
        self._thread = threading.Thread(target=self.server.serve_forever,
                                        kwargs={"poll_interval": self.poll_interval_s}, name=self.name, daemon=True)
        self._thread.start()

    def stop(self, timeout_s: float = 5.0) -> None:
        """Stop serving, free the port and join the thread; safe to call twice or before start.

        ``shutdown()`` only when the loop runs: it waits for the loop to acknowledge, so on a
        server that never started it would block for ever."""
        thread, self._thread = self._thread, None
        if thread is not None:
            self.server.shutdown()
            thread.join(timeout_s)
        self.server.server_close()


class Served:
    """``start``/``stop``/``with`` and the address for a class that serves through ``self._serving``."""

    _serving: BackgroundServer

    @property
    def host(self) -> str:
        return self._serving.host

    @property
    def port(self) -> int:
        return self._serving.port

    def start(self) -> Self:
        self._serving.start()
        return self

    def stop(self) -> None:
        self._serving.stop()

    def __enter__(self) -> Self:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()
