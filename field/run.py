"""Start one robot from its launch config: clock, Zenoh session, drivers, node, run log.

``field run CONFIG`` on a robot, and each robot process of ``field sim``. A run
directory gets the effective config (``config.yaml``, every SLAM engine parameter
filled in: ``field.engines.effective_slam_config``) and the run log
(``run.mcap``); SIGINT/SIGTERM stop the node gracefully (drivers and the Zenoh
session closed, the log finished).
"""

from __future__ import annotations

import dataclasses
import faulthandler
import gc
import signal
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from types import FrameType

import zenoh

from drivers.zenoh_config import zenoh_config
from estimation.fusion.messages import MessageKind
from field.bridges import Bridges, start_bridges
from field.clock import Clock, SimClockFollower, SystemClock
from field.code_identity import code_identity
from field.config import ClockSource, ConfigError, RobotConfig, dump
from field.device_host import HOSTED, DeviceHost
from field.devices import DEVICE_KINDS, Driver, open_device
from field.engines import effective_slam_config, make_slam_engine
from field.estimator import EstimatorSpec, LinkSpec, RobotEstimator
from field.node import RobotNode
from field.outputs import Outputs
from field.priority import ThreadFavour, check_priority
from field.recorder import RunRecorder
from field.reference_feed import DRAIN_S, REFERENCE_INPUT, ReferenceFeed, can_build
from field.slam_worker import SlamJobWorker

#: seconds after which a shutdown still in progress dumps all thread stacks
SHUTDOWN_REPORT_S = 10.0


class RunError(RuntimeError):
    """The robot could not start (clock, devices); the message says what and where."""


def estimator_spec(config: RobotConfig, start: float, epoch: int) -> EstimatorSpec:
    """The estimator's parameters from a launch config."""
    t = config.tracking
    links = []
    for n in config.neighbours:
        if not n.common_targets:
            raise ConfigError(
                "<config>",
                f"neighbours.{n.id}.common_targets",
                "not given",
                "list the targets this robot shares with the neighbour (field sim derives "
                "them from the fleet config)",
            )
        links.append(LinkSpec(n.id, MessageKind(n.rule.value), tuple(n.common_targets)))
    return EstimatorSpec(
        robot=config.id,
        targets=tuple(t.targets),
        links=tuple(links),
        dt=t.dt_s,
        process_noise=t.process_noise,
        prior_mean=t.prior.mean,
        prior_variance=t.prior.variance,
        prediction="filter" if t.mode.value == "hs_ci" else "conservative",
        fusion_period=config.fusion.period_s,
        start=start,
        epoch=epoch,
    )


@dataclass
class RobotRun:
    node: RobotNode
    session: zenoh.Session
    recorder: RunRecorder
    outputs: Outputs
    clock: Clock
    bridges: Bridges
    reference: ReferenceFeed | None = None
    problems: list[str] = dataclasses.field(default_factory=list)

    def close(self) -> None:
        """Stop the node, then close everything; the reference's input is finished last
        (its worker may still be catching up), and what went wrong is in ``problems``."""
        self.bridges.stop_inputs()  # no cmd_vel reaches a driver being closed
        self.node.stop()
        self.outputs.close()
        self.bridges.close()
        if isinstance(self.clock, SimClockFollower):
            self.clock.close()
        self.recorder.close()
        self.session.close()
        self.problems += self.node.shutdown_problems
        problem = self.reference.close() if self.reference is not None else None
        self.problems += [problem] if problem else []


def start_robot(config: RobotConfig, run_dir: Path, *, clock_timeout: float = 10.0) -> RobotRun:
    """Open everything and start the node; the caller stops it with ``RobotRun.close``.

    A ``runtime`` priority the process may not take raises ``PriorityError`` first,
    before anything is opened (no liveliness token appears and vanishes), as does a
    reference input asked of a ``lio_sam`` robot (``ConfigError``)."""
    check_priority(config.runtime)
    if config.logging.reference_inputs and not can_build(config.slam.engine):
        raise ConfigError(
            "<config>", "logging.reference_inputs", "true with slam.engine lio_sam",
            "the centralized reference cannot run LIO-SAM: set it false",
        )  # fmt: skip
    run_dir.mkdir(parents=True, exist_ok=True)
    # every engine parameter, defaults filled in: a replay builds the engine this run had
    dump(config.model_copy(update={"slam": effective_slam_config(config.slam)}),
         run_dir / "config.yaml")
    sys.setswitchinterval(config.runtime.gil_switch_interval_s)
    z = config.zenoh
    session = zenoh.open(zenoh_config(z.listen, z.connect, mode=z.mode, lease_ms=z.lease_ms))
    recorder = RunRecorder(run_dir / "run.mcap")
    try:
        bridges = start_bridges(config)
    except BaseException:
        recorder.close()
        session.close()
        raise
    outputs = Outputs(
        config.id, recorder, session, record_raw=config.logging.record_raw, sinks=bridges.sinks
    )
    drivers: dict[str, Driver] = {}
    clock: Clock = SystemClock()
    jobs: SlamJobWorker | None = None
    reference = None
    try:
        if config.logging.reference_inputs:  # started before the devices, as the SLAM worker
            reference = outputs.reference = ReferenceFeed(config, run_dir / REFERENCE_INPUT)
        if config.clock is ClockSource.SIM:
            clock = SimClockFollower(session)
            if not clock.wait_started(clock_timeout):
                raise RunError(
                    f"no sim clock on 'sim/clock' within {clock_timeout} s; is sim_hw running "
                    f"and reachable at {z.connect}?"
                )
        epoch = int(time.time() * 1000) & 0xFFFFFFFF  # grows across restarts (ms, wraps ~49 d)
        code = code_identity()  # reads the sources (~50 ms): before any device is open
        slam = make_slam_engine(config.slam, bridge=config.bridge, robot_id=config.id)
        runner = slam.job_runner()
        if runner is not None:  # ready before any device is open: no data waits on it
            jobs = SlamJobWorker(runner)
            jobs.wait_ready()
        urls = {kind: url for kind in DEVICE_KINDS if (url := getattr(config.devices, kind))}
        hosted = {k: u for k, u in urls.items() if config.runtime.device_process and k in HOSTED}
        if hosted:  # field/device_host.py: decoding off this process's GIL
            sinks = {kind: outputs.raw_cdr_sink(kind) for kind in hosted}
            drivers.update(DeviceHost.open(hosted, clock, sinks, config.id))
        for kind, url in urls.items():
            if kind not in hosted:
                drivers[kind] = open_device(kind, url, clock.now, outputs.raw_sink(kind), config.id)
        if "base" in drivers and not config.drive:
            bridges.attach_base(drivers["base"])
        start = clock.now()
        recorder.metadata("run", {"robot": config.id, "start": repr(start), "epoch": epoch})
        recorder.metadata("code", code)
        estimator = RobotEstimator(estimator_spec(config, start, epoch), slam)
        node = RobotNode(
            config, estimator, clock, session, drivers, outputs, epoch=epoch, jobs=jobs
        )
        # bridge detections and LIO-SAM's outputs -> the node's queue, before the node
        # starts: nothing that arrives meanwhile is lost (the queue holds it)
        bridges.attach_node(node.inject, clock.now, outputs, estimator.slam)
        node.start()
        gc.freeze()  # set-up objects leave the collector's scans: no 100+ ms gen-2 pauses
    except BaseException:
        bridges.stop_inputs()
        for driver in drivers.values():
            driver.close()
        if jobs is not None:
            jobs.close()
        if reference is not None:
            reference.abort()
        outputs.close()
        bridges.close()
        if isinstance(clock, SimClockFollower):
            clock.close()
        recorder.close()
        session.close()
        raise
    return RobotRun(node, session, recorder, outputs, clock, bridges, reference)


def run_until_signalled(config: RobotConfig, run_dir: Path) -> int:
    """``field run``: start, then stop on SIGINT/SIGTERM or when the node fails.
    Meanwhile Zenoh's threads get ``runtime.zenoh_realtime``, and the node's other
    threads ``runtime.node_realtime``, as they appear."""
    stop = threading.Event()
    favour = ThreadFavour(config.runtime)

    def on_signal(signum: int, _frame: FrameType | None) -> None:
        stop.set()

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        robot = start_robot(config, run_dir)
        try:
            while not stop.wait(0.2):
                if robot.node.wait(0):
                    break
                if favoured := favour.update():
                    names = ", ".join(sorted(favoured.values()))
                    print(f"{config.id}: SCHED_FIFO for threads {names}", flush=True)
        finally:
            # a shutdown that hangs shows every thread's stack in the process log
            draining = DRAIN_S if robot.reference is not None else 0.0  # may take that long
            faulthandler.dump_traceback_later(SHUTDOWN_REPORT_S + draining, exit=False)
            print(f"{config.id}: stopping", flush=True)
            robot.close()
            faulthandler.cancel_dump_traceback_later()
            for problem in robot.problems:
                print(f"{config.id}: while stopping: {problem}", flush=True)
            print(f"{config.id}: stopped", flush=True)
        if robot.node.error is not None:
            print(f"{config.id}: stopped on error: {robot.node.error!r}")
            return 1
        return 0
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
