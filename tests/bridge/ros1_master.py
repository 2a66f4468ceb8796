"""A real ROS 1 master for tests: ``roscore -p PORT`` on loopback (ros-zenoh-integration.md §4).

Fails (never skips) with a clear message when roscore is missing or does not come up.
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import time
import xmlrpc.client
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def ros1_env(port: int, home: Path) -> dict[str, str]:
    env = dict(os.environ)
    env.update(
        ROS_MASTER_URI=f"http://127.0.0.1:{port}",
        ROS_IP="127.0.0.1",
        ROS_HOSTNAME="127.0.0.1",
        ROS_HOME=str(home),
        ROS_LOG_DIR=str(home / "log"),
        PYTHONPATH=str(Path(__file__).resolve().parents[2]),
    )
    return env


@contextmanager
def roscore(home: Path, timeout: float = 20.0) -> Iterator[dict[str, str]]:
    """Start roscore on a free port; yield the environment for its clients; stop it."""
    exe = shutil.which("roscore")
    if exe is None:
        raise RuntimeError(
            "roscore not found: install Debian's ROS 1 (bash scripts/system-deps.sh)"
        )
    port = free_port()
    env = ros1_env(port, home)
    log = open(home / "roscore.log", "w")  # noqa: SIM115 - closed below
    proc = subprocess.Popen(
        [exe, "-p", str(port)], env=env, stdout=log, stderr=subprocess.STDOUT,
        start_new_session=True,
    )  # fmt: skip
    try:
        master = xmlrpc.client.ServerProxy(env["ROS_MASTER_URI"])
        deadline = time.monotonic() + timeout
        while True:
            try:
                code, _, _ = master.getSystemState("/probe")
                if code == 1:
                    break
            except OSError:
                pass
            if proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(
                    f"roscore did not come up on port {port}: "
                    f"{(home / 'roscore.log').read_text()[-2000:]}"
                )
            time.sleep(0.1)
        yield env
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGINT)
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
        log.close()
