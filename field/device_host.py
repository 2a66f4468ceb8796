"""The robot's device drivers in a process of their own, off the node's GIL.

Why (issue 5, detection latency): in the node process, the lidar, CAN and MAVLink
reader threads decode in Python and hold the GIL that the estimator thread needs; py-spy
on the lidar robot put 22 %, 19 % and 17 % of the process's samples in them (estimator
25 %). A detection that arrived meanwhile waited for the GIL, and a reader holding it
could itself be preempted by the other robot's real-time estimator (two robots, two
cores): the ``blocked`` off-CPU time of benchmarks/field.py.

How: ``DeviceHost.open`` spawns one child (``spawn``: the node has Zenoh threads, no
fork) that opens the live drivers (``field.devices.open_device``) and runs one relay
thread per device: each value the driver delivers goes to the node over that device's
pipe, with the raw frames received since the previous one, already serialized as the
log's ``RawFrame`` messages (``recorder.raw_frame_cdr``: that work moves too). In the
node, ``HostedDriver`` stands in for the driver: ``recv`` writes the frames to the log
and returns the value, so ``field.inputs.NodeInputs`` reads it as any driver (indices,
journal, lidar backpressure unchanged); ``command_velocity``, ``stop`` and ``health``
are calls into the child, answered over the control pipe (a command that fails raises
in the node as it would in-process). ``field replay`` decodes the recording in-process
as before: the bytes and stamps are the ones the child's drivers used.

Clock: the child's drivers stamp with the node's clock: the system clock on a robot
(read in the child), or the sim time the node follows, which ``SimClockFollower``
mirrors into a shared double on every tick.

Lifecycle: a device that cannot be opened fails ``open`` with the ``DeviceError`` the
child reported (the child is gone by then); a driver error in the child reaches the
node as a ``DeviceError`` from ``recv`` (the node stops, visibly); the child exits once
the node closed every device, or when its control pipe closes (the node died).
"""

from __future__ import annotations

import multiprocessing
import signal
import threading
from collections.abc import Callable
from multiprocessing.connection import Connection
from typing import Any

from drivers.raw import RawSink
from field.clock import Clock, SimClockFollower, SystemClock
from field.devices import DeviceError, open_device, prepare_device
from field.proc_stats import name_process

#: the device kinds hosted in the child (the detections driver stays: it is Zenoh's, and
#: the estimator thread pulls it, field/inputs.py)
HOSTED = ("base", "autopilot", "lidar")
#: seconds the node waits for the child to open its devices (imports included)
OPEN_TIMEOUT_S = 60.0
#: seconds a call into the child (a command, a close) may take
CALL_TIMEOUT_S = 10.0
#: the child's process name (``/proc/<pid>/comm``; field/proc_stats.py ``CHILD_NAMES``)
PROCESS_NAME = "field-devices"

Frames = list[tuple[str, float, bytes]]


class DeviceHost:
    """One child process holding the drivers of ``specs`` (kind -> URL); see the module."""

    def __init__(self, process: Any, control: Connection, kinds: list[str]) -> None:
        self._process = process
        self._control = control
        self._lock = threading.Lock()
        self._open = set(kinds)
        self._broken = ""

    @classmethod
    def open(
        cls,
        specs: dict[str, str],
        clock: Clock,
        raw_sinks: dict[str, RawSink | None],
        robot_id: str,
    ) -> dict[str, HostedDriver]:
        """Start the child, open ``specs`` there; a ``HostedDriver`` per kind.
        ``raw_sinks``: per kind, ``Outputs.raw_cdr_sink`` (``None``: raw not recorded)."""
        ctx = multiprocessing.get_context("spawn")
        shared = None
        if isinstance(clock, SimClockFollower):
            shared = ctx.RawValue("d", clock.now())
            clock.mirror_to(shared)
        elif not isinstance(clock, SystemClock):
            raise DeviceError(f"a device process needs the system or the sim clock, not {clock!r}")
        control, child_control = ctx.Pipe()
        pipes = {kind: ctx.Pipe(duplex=False) for kind in specs}
        record = {kind: raw_sinks.get(kind) is not None for kind in specs}
        process = ctx.Process(
            target=_serve,
            args=(specs, robot_id, shared, record, {k: w for k, (_, w) in pipes.items()},
                  child_control),
            name=PROCESS_NAME,
            daemon=True,
        )  # fmt: skip
        process.start()
        child_control.close()
        for _, writer in pipes.values():
            writer.close()
        if not control.poll(OPEN_TIMEOUT_S):
            process.kill()
            raise DeviceError(f"the device process opened nothing within {OPEN_TIMEOUT_S} s")
        try:
            reply = control.recv()
        except EOFError:
            process.join(5.0)
            raise DeviceError(
                f"the device process exited (code {process.exitcode}) before opening "
                f"{', '.join(specs)}"
            ) from None
        if reply[0] != "ready":
            process.join(5.0)
            raise DeviceError(reply[1])
        host = cls(process, control, list(specs))
        return {
            kind: HostedDriver(kind, host, reader, raw_sinks.get(kind))
            for kind, (reader, _) in pipes.items()
        }

    def call(self, kind: str, method: str, *args: Any) -> Any:
        """``method(*args)`` on the child's ``kind`` driver; its result, or its error.
        A call left unanswered (timeout, or the child died) ends the host's calls: a late
        answer would otherwise be taken for the next call's."""
        with self._lock:
            if self._broken or not self._process.is_alive():
                why = self._broken or f"exit code {self._process.exitcode}"
                raise DeviceError(f"{kind}: the device process is gone ({why})")
            try:
                self._control.send((kind, method, args))
                if not self._control.poll(CALL_TIMEOUT_S):
                    self._broken = f"{kind}.{method} not answered within {CALL_TIMEOUT_S} s"
                    raise DeviceError(f"{kind}: the device process is stuck ({self._broken})")
                ok, result = self._control.recv()
            except (EOFError, BrokenPipeError):
                self._broken = f"it exited during {kind}.{method}"
                raise DeviceError(f"{kind}: the device process is gone ({self._broken})") from None
        if not ok:
            raise DeviceError(f"{kind}.{method} in the device process: {result}")
        return result

    def close_device(self, kind: str) -> None:
        """Close ``kind`` in the child; the last one closed ends the child."""
        try:
            self.call(kind, "close")
        finally:
            self._open.discard(kind)
            if not self._open:
                self._control.close()
                self._process.join(CALL_TIMEOUT_S)
                if self._process.is_alive():
                    self._process.kill()


class HostedDriver:
    """The node's stand-in for a driver in the device process (module docstring)."""

    #: ``field.devices.prepare_device`` runs in the child, next to the driver
    prepares_itself = True

    def __init__(
        self, kind: str, host: DeviceHost, pipe: Connection, raw_sink: RawSink | None
    ) -> None:
        self.kind = kind
        self._host = host
        self._pipe = pipe
        self._raw_sink = raw_sink

    def recv(self, timeout: float | None = None) -> Any:
        """The driver's next value, its raw frames logged first; ``None`` on timeout."""
        if not self._pipe.poll(timeout):
            return None
        try:
            frames, value, error = self._pipe.recv()
        except EOFError:
            raise DeviceError(f"{self.kind}: the device process stopped relaying") from None
        if self._raw_sink is not None:
            for frame in frames:
                self._raw_sink(*frame)
        if error:
            raise DeviceError(f"{self.kind} in the device process: {error}")
        return value

    def command_velocity(self, v: float, omega: float) -> None:
        self._host.call(self.kind, "command_velocity", v, omega)

    def stop(self) -> None:
        self._host.call(self.kind, "stop")

    def health(self) -> Any:
        return self._host.call(self.kind, "health")

    def close(self) -> None:
        self._pipe.close()  # first: a relay blocked on a full pipe gets EPIPE and ends
        self._host.close_device(self.kind)


# ---------------------------------------------------------------------- the child
class _Pending:
    """Raw frames a driver received since its last value, as logged CDR bytes."""

    def __init__(self, kind: str) -> None:
        from field.recorder import raw_frame_cdr

        self._cdr = raw_frame_cdr
        self.kind = kind
        self.frames: Frames = []

    def add(self, channel: str, stamp: float, data: bytes) -> None:
        self.frames.append((channel, stamp, self._cdr(f"{self.kind}/{channel}", stamp, data)))

    def take(self) -> Frames:
        frames, self.frames = self.frames, []
        return frames


def _relay(
    kind: str, driver: Any, pending: _Pending | None, pipe: Connection, stop: threading.Event
) -> None:
    """The child's reader of one device: every value, with its frames, to the node."""
    try:
        prepare_device(kind, driver, stop.is_set)
        while not stop.is_set():
            value = driver.recv(0.2)
            frames = pending.take() if pending is not None else []
            if value is not None or frames:
                pipe.send((frames, value, ""))
    except (BrokenPipeError, EOFError):
        return  # the node closed its end: it is stopping
    except Exception as exc:  # the node raises it from recv; nothing is lost here
        if not stop.is_set():
            pipe.send(([], None, f"{type(exc).__name__}: {exc}"))


def _serve(
    specs: dict[str, str],
    robot_id: str,
    shared: Any,
    record: dict[str, bool],
    pipes: dict[str, Connection],
    control: Connection,
) -> None:
    """The child's main: open, relay, answer calls until the node is done. It ignores
    SIGINT and SIGTERM, which reach the whole process group on a Ctrl-C or a service
    stop: the node, stopping, closes its devices itself (or, killed, its pipe)."""
    name_process(PROCESS_NAME)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    clock: Callable[[], float] = (lambda: shared.value) if shared is not None else SystemClock().now
    drivers: dict[str, Any] = {}
    pending: dict[str, _Pending | None] = {}
    try:
        for kind, url in specs.items():
            pending[kind] = _Pending(kind) if record[kind] else None
            sink = pending[kind].add if pending[kind] is not None else None  # type: ignore[union-attr]
            drivers[kind] = open_device(kind, url, clock, sink, robot_id)
    except Exception as exc:
        for driver in drivers.values():
            driver.close()
        control.send(("error", str(exc)))
        return
    stops = {kind: threading.Event() for kind in drivers}
    threads = {
        kind: threading.Thread(
            target=_relay, args=(kind, d, pending[kind], pipes[kind], stops[kind]),
            name=f"{kind}-relay", daemon=True,
        )
        for kind, d in drivers.items()
    }  # fmt: skip
    for thread in threads.values():
        thread.start()
    control.send(("ready", ""))
    try:
        while drivers:
            kind, method, args = control.recv()
            if method == "close":
                stops[kind].set()
                threads[kind].join(2.0)
                pipes[kind].close()
                driver = drivers.pop(kind)
            else:
                driver = drivers[kind]
            try:
                control.send((True, getattr(driver, method)(*args)))
            except Exception as exc:  # the node raises it as the caller's error
                control.send((False, f"{type(exc).__name__}: {exc}"))
    except EOFError:  # the node is gone: close what is left
        for kind, driver in drivers.items():
            stops[kind].set()
            driver.close()
