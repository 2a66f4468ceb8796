"""A CAN bus shared across processes: a python-can-remote server on loopback.

The machines have no kernel SocketCAN (reference/platform-notes.md section 4), so
emulated controllers and drivers in different processes meet on a python-can
``virtual`` bus served by python-can-remote. Clients connect with
``can.Bus(interface="remote", channel=server.channel)`` or, for a driver URL,
``server.url`` (``remote:127.0.0.1:PORT``).

``RemoteCanServer`` runs ``python -m sim_hw.can_bus`` in a subprocess: the same
``can_remote.server.RemoteServer`` that ``python -m can_remote -i virtual -c NAME``
starts, but bound to port 0 so the kernel picks a free port (no race), with the
chosen port printed on stdout and logging kept to warnings.

What it does not model (python-can ``virtual``): arbitration, bandwidth, bus-off,
error counters. Frames a client sends reach every other client, not itself, with the
sender's ``Message.timestamp`` (``preserve_timestamps``): the Lynx twin stamps each
frame with the sim time it is sent at, which is what SocketCAN's receive timestamp
gives a driver on the robot (``drivers.husky_base``).
"""

from __future__ import annotations

import argparse
import logging
import subprocess
import sys
import tempfile
from types import TracebackType
from typing import IO

DEFAULT_CHANNEL = "fieldstack"
_READY = "PORT "


class CanServerError(RuntimeError):
    """The CAN server did not start or stopped unexpectedly."""


class RemoteCanServer:
    """Start and stop a python-can-remote server process on 127.0.0.1."""

    def __init__(self, channel_name: str = DEFAULT_CHANNEL, host: str = "127.0.0.1") -> None:
        self.channel_name = channel_name
        self.host = host
        self.port: int | None = None
        self._proc: subprocess.Popen[str] | None = None
        self._stderr: IO[str] | None = None

    @property
    def channel(self) -> str:
        """``host:port`` for ``can.Bus(interface="remote", channel=...)``."""
        if self.port is None:
            raise CanServerError("server not started")
        return f"{self.host}:{self.port}"

    @property
    def url(self) -> str:
        """Driver URL (``remote:host:port``)."""
        return f"remote:{self.channel}"

    def start(self) -> RemoteCanServer:
        if self._proc is not None:
            raise CanServerError("server already started")
        # stderr goes to a file, never a pipe that could fill up; closed by stop().
        self._stderr = tempfile.TemporaryFile(mode="w+")  # noqa: SIM115
        cmd = [
            sys.executable,
            "-m",
            "sim_hw.can_bus",
            "--channel",
            self.channel_name,
            "--host",
            self.host,
        ]
        self._proc = subprocess.Popen(
            cmd,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=self._stderr,
            text=True,
        )
        assert self._proc.stdout is not None
        line = self._proc.stdout.readline()  # returns "" if the process dies first
        if not line.startswith(_READY):
            detail = self.stderr_text()
            self.stop()
            raise CanServerError(f"CAN server failed to start: {line!r} {detail}")
        self.port = int(line[len(_READY) :])
        return self

    def stop(self, timeout: float = 5.0) -> None:
        """Terminate the server (SIGTERM, then SIGKILL) and reap it."""
        proc, self._proc = self._proc, None
        if proc is None:
            return
        if proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(timeout)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout)
        if proc.stdout is not None:
            proc.stdout.close()
        if self._stderr is not None:
            self._stderr.close()
            self._stderr = None

    def stderr_text(self) -> str:
        """What the server wrote on stderr so far (for failure messages)."""
        if self._stderr is None:
            return ""
        self._stderr.flush()
        self._stderr.seek(0)
        return self._stderr.read()

    @property
    def running(self) -> bool:
        return self._proc is not None and self._proc.poll() is None

    def __enter__(self) -> RemoteCanServer:
        return self.start()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.stop()


def serve(channel_name: str, host: str, port: int) -> None:
    """Serve a ``virtual`` bus named ``channel_name``; print the bound port, then block."""
    from can_remote.server import RemoteServer

    logging.basicConfig(level=logging.WARNING)
    # Receivers see the sender's timestamp (a Lynx twin stamps frames with sim time,
    # as SocketCAN stamps them at the kernel), not the server's wall clock.
    server = RemoteServer(
        host, port, bustype="virtual", channel=channel_name, preserve_timestamps=True
    )
    print(f"{_READY}{server.server_port}", flush=True)
    try:
        server.serve_forever()
    finally:
        server.server_close()


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m sim_hw.can_bus", description=__doc__)
    parser.add_argument("--channel", default=DEFAULT_CHANNEL, help="virtual bus name")
    parser.add_argument("--host", default="127.0.0.1", help="loopback address to bind")
    parser.add_argument("--port", type=int, default=0, help="TCP port (0: pick a free one)")
    args = parser.parse_args(argv)
    serve(args.channel, args.host, args.port)


if __name__ == "__main__":
    main()
