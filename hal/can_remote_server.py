"""A python-can-remote server as a real child process, serving a python-can ``virtual`` bus.

Clients connect with ``can.Bus(interface="remote", channel=server.url)``; every client of one
server shares the server's virtual channel, so two clients (the host HAL and the SIL target)
see each other's frames. The server listens on 127.0.0.1 only.

Use it as a context manager so that the child is always reaped::

    with RemoteBusServer("sil") as server:
        bus = can.Bus(interface="remote", channel=server.url)
        ...

On exit the child gets SIGTERM, then SIGKILL if it has not ended within ``stop_timeout_s``,
and is waited for in both cases, also when the body raised.
"""

from __future__ import annotations

import socket
import subprocess
import sys
import tempfile
import time
from typing import IO, Final

from firmware_py.core.processes import die_with_parent

__all__ = ["RemoteBusServer", "RemoteServerError", "free_port", "port_is_free"]

HOST: Final = "127.0.0.1"
#: Attempts when the port is chosen here (another process may grab a free port in between).
_START_ATTEMPTS: Final = 3
_CONNECT_RETRY_S: Final = 0.02


class RemoteServerError(RuntimeError):
    """The server process did not start (its stderr tail is in the message)."""


def port_is_free(port: int) -> bool:
    """True if nothing listens on TCP ``port`` of 127.0.0.1 right now (a port left in
    TIME_WAIT by a server that just stopped counts as free, as the server reuses it)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((HOST, port))
        except OSError:
            return False
    return True


def free_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago (bind to port 0, read, close)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((HOST, 0))
        return int(s.getsockname()[1])


class RemoteBusServer:
    """``python -m can_remote -i virtual -c <channel> -H 127.0.0.1 -p <port>`` as a child.

    Args:
        channel: Name of the virtual CAN channel the server hosts.
        port: TCP port; 0 picks a free one (binding a socket on 127.0.0.1 first).
        start_timeout_s: How long :meth:`start` waits for the server to accept connections.
        stop_timeout_s: How long :meth:`stop` waits after SIGTERM before SIGKILL (and again
            after SIGKILL).
    """

    def __init__(self, channel: str = "rbfbot", port: int = 0, *, start_timeout_s: float = 10.0,
                 stop_timeout_s: float = 3.0) -> None:
        if not 0 <= port <= 65535:
            raise ValueError(f"port {port!r} out of range")
        self.channel = channel
        self.requested_port = port
        self.start_timeout_s = start_timeout_s
        self.stop_timeout_s = stop_timeout_s
        self.port = 0
        #: Exit code of the child after :meth:`stop` (None before).
        self.returncode: int | None = None
        self.process: subprocess.Popen[bytes] | None = None
        self._stderr: IO[bytes] | None = None

    @property
    def url(self) -> str:
        """The python-can channel for ``interface="remote"``: ``ws://127.0.0.1:<port>/``."""
        if self.port == 0:
            raise RemoteServerError("server not started")
        return f"ws://{HOST}:{self.port}/"

    @property
    def pid(self) -> int | None:
        """Process id of the child while it exists."""
        return self.process.pid if self.process is not None else None

    def is_running(self) -> bool:
        """True while the child process is alive."""
        return self.process is not None and self.process.poll() is None

    def command(self, port: int) -> list[str]:
        """The child's command line for ``port``."""
        return [sys.executable, "-m", "can_remote", "-i", "virtual", "-c", self.channel,
                "-H", HOST, "-p", str(port)]

    def start(self) -> RemoteBusServer:
        """Start the child and wait until it accepts TCP connections; returns self.

        Raises :class:`RemoteServerError` if it exits or does not answer in time (the child
        is reaped in both cases).
        """
        if self.process is not None:
            raise RemoteServerError("server already started")
        attempts = _START_ATTEMPTS if self.requested_port == 0 else 1
        last: RemoteServerError | None = None
        for _ in range(attempts):
            port = self.requested_port or free_port()
            if not port_is_free(port):
                last = RemoteServerError(f"port {port} on {HOST} is in use (another bus "
                                         "server, e.g. a second rbfbot sim --start-bus-server?)")
                continue
            try:
                self._spawn(port)
                self._wait_accepting(port)
            except RemoteServerError as exc:
                last = exc
                self.stop()
                continue
            except BaseException:
                self.stop()
                raise
            self.port = port
            return self
        assert last is not None
        raise last

    def _spawn(self, port: int) -> None:
        self._stderr = tempfile.TemporaryFile()
        # Its own session: a terminal's Ctrl-C goes to our process group, and the bus must
        # outlive it until our own shutdown (the target first, then the server) is done; it
        # still dies with us on SIGKILL (die_with_parent).
        self.process = subprocess.Popen(self.command(port), stdin=subprocess.DEVNULL,
                                        stdout=subprocess.DEVNULL, stderr=self._stderr,
                                        preexec_fn=die_with_parent(), start_new_session=True)

    def _stderr_tail(self, n: int = 2000) -> str:
        f = self._stderr
        if f is None:
            return ""
        f.flush()
        f.seek(0)
        return f.read()[-n:].decode("utf-8", "replace")

    def _wait_accepting(self, port: int) -> None:
        assert self.process is not None
        deadline = time.monotonic() + self.start_timeout_s
        while True:
            if self.process.poll() is not None:
                raise RemoteServerError(f"can_remote server exited with {self.process.returncode}"
                                        f" on port {port}:\n{self._stderr_tail()}")
            try:
                with socket.create_connection((HOST, port), timeout=0.5):
                    return
            except OSError:
                pass
            if time.monotonic() >= deadline:
                raise RemoteServerError(f"can_remote server not accepting on {HOST}:{port} "
                                        f"after {self.start_timeout_s:g} s:\n"
                                        f"{self._stderr_tail()}")
            time.sleep(_CONNECT_RETRY_S)

    def stop(self) -> int | None:
        """Terminate the child (SIGTERM, SIGKILL after ``stop_timeout_s``) and reap it.

        Safe to call twice; returns the exit code (None if nothing was running).
        """
        proc, self.process = self.process, None
        code: int | None = None
        try:
            if proc is not None:
                if proc.poll() is None:
                    proc.terminate()
                    try:
                        proc.wait(self.stop_timeout_s)
                    except subprocess.TimeoutExpired:
                        proc.kill()
                        proc.wait(self.stop_timeout_s)
                code = self.returncode = proc.returncode
        finally:
            if self._stderr is not None:
                self._stderr.close()
                self._stderr = None
            self.port = 0
        return code

    def __enter__(self) -> RemoteBusServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()
