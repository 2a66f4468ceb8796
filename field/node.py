"""The robot node: drivers, links and the recorder around one ``RobotEstimator``.

Threads (all stopped by ``stop()``; the node closes what it opened):

- one reader per device, except the detections driver, which the estimator thread
  drains when its receiving thread says a detection arrived (``field.inputs``: the
  backpressure policy, why detections have no reader). Detections, link frames and
  SLAM job outcomes overtake the device measurements waiting (``field.events``); a
  burst of detections is taken at once, as one batch. Measurements keep their order
  among themselves (deprioritising scans starved them when the queue was busy);
- the links' receiving threads (drivers/zenoh_receiver.py) and Zenoh's liveliness
  callbacks put link events (frames, liveliness) in the same queue;
- SLAM's deferred jobs (keyframe registration) run in a worker process
  (``field.slam_worker``, given ready); their outcomes come back as events;
- one estimator thread consumes the queue in order — the only thread that touches
  the estimator — and journals what it consumed (``field replay`` feeds the same events
  in the same order: ``field.journal``; ``Outputs.consumed`` gets each measurement). It
  times each event and each detection's path (``field.latency``, component ``latency``).

Estimates: right after a batch of held detections is processed, before their pose
information goes back to SLAM, the detected targets' estimates go out
(``RobotEstimator.on_released`` → ``Outputs.after_detections``); the full estimates
(targets and SLAM pose) at every round close. Rounds: when the estimator says one is
due, its frames go out on the links; it closes when nothing is awaited from a live
neighbour, or after the ``FusionSchedule`` timeout on the node's clock (missing links
degrade).
"""

from __future__ import annotations

import functools
import threading
from collections import Counter
from collections.abc import Callable
from typing import Any

import zenoh

from estimation.fusion.messages import FusionMessage
from estimation.fusion.wire import Ack, encode
from estimation.types import LidarScan, TargetDetection
from field.clock import Clock
from field.config import RobotConfig
from field.devices import Driver
from field.drive import stream_drive
from field.estimator import RobotEstimator
from field.events import DeviceReady, EventQueue, JobOutcomeEvent, MeasurementEvent, is_detection
from field.inputs import NodeInputs
from field.journal import Journal, belief_digest, digest
from field.latency import LatencyProbe, wall
from field.links import LinkEvent, LinkEventKind, ZenohLink, alive_key
from field.outputs import Outputs, link_components
from field.priority import favour_this_thread
from field.slam_worker import SlamJobWorker

#: node-clock seconds between periodic health records (backlog and link state)
HEALTH_PERIOD_S = 1.0


class RobotNode:
    """Runs one robot: ``start()``, then ``stop()`` (or use it as a context manager)."""

    def __init__(
        self,
        config: RobotConfig,
        estimator: RobotEstimator,
        clock: Clock,
        session: zenoh.Session,
        drivers: dict[str, Driver],
        outputs: Outputs,
        *,
        epoch: int = 0,
        max_pending_scans: int = 4,
        jobs: SlamJobWorker | None = None,
    ) -> None:
        self.config = config
        self.estimator = estimator
        self.clock = clock
        self.session = session
        self.drivers = drivers
        self.outputs = outputs
        self.epoch = epoch
        self.events = EventQueue()
        self.journal = Journal(outputs.record_journal)
        self.latency = LatencyProbe(estimator.spec.dt)
        self.counts: Counter[str] = Counter()
        self._stop = threading.Event()
        self.inputs = NodeInputs(
            drivers, self.events, outputs, self.latency, self.counts, self._stop,
            max_pending_scans,
        )
        self._threads: list[threading.Thread] = []
        self._links: dict[str, ZenohLink] = {}
        self._token: Any = None
        self._round_opened: float | None = None
        if (jobs is None) != (estimator.slam.job_runner() is None):
            raise ValueError("RobotNode: a SLAM job worker exactly when SLAM defers jobs")
        self._jobs = jobs
        self._event_start = 0.0  # wall time the current event's processing started
        self._next_health: float | None = None
        self.error: BaseException | None = None
        self.shutdown_problems: list[str] = []

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> None:
        self._token = self.session.liveliness().declare_token(alive_key(self.config.id))
        me, epoch = self.config.id, self.epoch
        for n in self.config.neighbours:
            self._links[n.id] = ZenohLink(self.session, me, n.id, epoch, self.events)
        if self._jobs is not None:
            self._jobs.attach(lambda outcome: self.events.put(JobOutcomeEvent(outcome)), self._fail)
        for name, reader in self.inputs.start():
            self._spawn(name, reader)
        self.estimator.on_released = self._after_detections
        self.latency.watch_gc()
        self._spawn("estimator", self._estimate)
        if self.config.drive and "base" in self.drivers:
            drive = functools.partial(
                stream_drive, self.drivers["base"], self.config.drive, self.clock, self._stop
            )
            self._spawn("drive", drive)

    def _spawn(self, name: str, target: Callable[[], None]) -> None:
        thread = threading.Thread(target=self._guard(target), name=f"{self.config.id}-{name}")
        thread.daemon = True
        thread.start()
        self._threads.append(thread)

    def _guard(self, target: Callable[[], None]) -> Callable[[], None]:
        def run() -> None:
            try:
                target()
            except BaseException as exc:  # a dead thread must stop the node, visibly
                self._fail(exc)
                raise

        return run

    def _fail(self, exc: BaseException) -> None:
        self.error = exc
        self._stop.set()

    def stop(self, timeout: float = 5.0) -> None:
        """Stop the threads, then close links, token and drivers; finish the outputs.

        Every closer runs even if an earlier one fails (a device already gone raises);
        the failures are kept in ``shutdown_problems`` and reported in the last health.
        """
        self._stop.set()
        for thread in self._threads:
            thread.join(timeout)
        self.latency.close()  # after the estimator thread: it reads the probe's file
        closers: list[tuple[str, Callable[[], None]]] = [
            (f"link {peer}", link.close) for peer, link in self._links.items()
        ]
        if self._token is not None:
            closers.append(("liveliness token", self._token.undeclare))
            self._token = None
        closers += [(f"driver {name}", d.close) for name, d in self.drivers.items()]
        if self._jobs is not None:
            closers.append(("slam job worker", self._jobs.close))
        for name, closer in closers:
            try:
                closer()
            except Exception as exc:  # keep closing the rest; reported below
                self.shutdown_problems.append(f"{name}: {exc!r}")
        self.outputs.flush(self.clock.now(), self)

    def wait(self, timeout: float | None = None) -> bool:
        """Block until the node stopped (e.g. a thread failed); True if it did."""
        return self._stop.wait(timeout)

    def __enter__(self) -> RobotNode:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # ------------------------------------------------------------------ readers
    def inject(self, device: str, value: Any) -> int:
        """Queue a bridge-fed ``device``'s next measurement (``NodeInputs.inject``)."""
        return self.inputs.inject(device, value)

    # ------------------------------------------------------------------ estimator
    def _estimate(self) -> None:
        favour_this_thread(self.config.runtime)  # a PriorityError stops the node (_guard)
        while not self._stop.is_set():
            event = self.events.get(timeout=0.05)
            start = self._event_start = self.latency.event_started()
            if event is not None:
                self.latency.served(self._dispatch(event), wall() - start)
            self._submit_jobs()
            start = self._event_start = self.latency.event_started()
            if self._rounds():
                self.latency.served("round", wall() - start)
            self._periodic_health()
            if not self.events.qsize():  # idle: the next prediction, ahead
                self.estimator.prepare()

    def _dispatch(self, event: Any) -> str:
        """Hand one event to the estimator; its kind, for the service-time statistics."""
        if isinstance(event, DeviceReady):
            pulled = self.inputs.pull(event.device)
            if not pulled:
                return "device_ready_drained"  # an earlier pull took it
            self._detections([*pulled, *self.events.take_detections()])
            return "detections"
        if is_detection(event):
            self._detections([event, *self.events.take_detections()])
            return "detections"
        if isinstance(event, MeasurementEvent):
            self._measurement(event)
            return type(event.value).__name__
        if isinstance(event, LinkEvent):
            self._link_event(event)
            return f"link_{event.kind.value}"
        self._job_outcome(event.outcome)
        return "slam_job"

    def _submit_jobs(self) -> None:
        if self._jobs is not None:
            for job in self.estimator.take_jobs():
                self._jobs.submit(job)

    def _job_outcome(self, outcome: Any) -> None:
        self.journal.job(self.clock.now(), int(outcome.job_id), digest(outcome))
        self.estimator.finish_job(outcome)
        self.counts["slam_jobs"] += 1

    def _after_detections(self) -> None:
        """Publish the detected targets' estimates as soon as their detections are in
        (the estimator's ``on_released`` hook: ingest, a round's open or close)."""
        released = self.estimator.take_released()
        if released:
            self.outputs.after_detections(self.clock.now(), self.estimator, released)
            now = wall()
            for det in released:
                self.latency.published(det.target_id, det.stamp, now, self._event_start)

    def _detections(self, events: list[MeasurementEvent]) -> None:
        """A burst of detections (one message per target) is one batch: held, then
        released together, so a stamp's detections share one SLAM marginal."""
        for event in events:
            self._measurement(event, release=False)
        self.journal.release(self.clock.now())
        self.estimator.release()

    def _measurement(self, event: MeasurementEvent, *, release: bool = True) -> None:
        if isinstance(event.value, LidarScan):
            self.inputs.scan_taken()
        elif isinstance(event.value, TargetDetection):
            self.latency.dequeued(event.value.target_id, event.value.stamp, wall())
        self.journal.measurement(event.value.stamp, event.device, event.index, digest(event.value))
        self.outputs.consumed(event.value)
        self.estimator.ingest(event.value, release=release)
        self.counts["measurements"] += 1

    def _link_event(self, event: LinkEvent) -> None:
        if event.kind is LinkEventKind.PEER_RESTARTED:
            self.journal.restart(self.clock.now(), event.peer, self._links[event.peer].peer_epoch)
            self.estimator.peer_restarted(event.peer, self._links[event.peer].peer_epoch or 0)
        elif event.kind in (LinkEventKind.MESSAGE, LinkEventKind.ACK):
            frame = event.frame
            assert frame is not None
            self.journal.frame(self.clock.now(), event.peer, encode(frame))
            reply = self.estimator.receive(frame)
            self.outputs.link_frame(self.clock.now(), frame, "in", self.estimator)
            if reply is not None:
                self._send(reply)
        else:
            self.outputs.peer_state(self.clock.now(), event.peer, event.kind.value)

    def _send(self, frame: FusionMessage | Ack) -> None:
        link = self._links.get(frame.recipient)
        if link is None:
            return
        link.send(frame)
        self.outputs.link_frame(self.clock.now(), frame, "out", self.estimator)

    def _rounds(self) -> bool:
        """Open the due round, close it when complete or timed out; repeat while due
        (True if a round was opened or closed). ``field replay`` reproduces exactly
        this: rounds open whenever the estimator says one is due (after every event),
        and close where the journal says."""
        est = self.estimator
        acted = False
        while True:
            if est.round_due():
                acted = True
                for frame in est.open_round():
                    if isinstance(frame, FusionMessage) and not self._peer_alive(frame.recipient):
                        continue  # nobody to talk to: the round will mark it missed
                    self._send(frame)
                self._round_opened = self.clock.monotonic()
                self.counts["rounds"] += 1
            if not est.round_open:
                return acted
            if not self._round_may_close():
                return acted
            acted = True
            self.journal.close_round(self.clock.now(), belief_digest(est.tracking.belief))
            est.close_round()
            self._round_opened = None
            self.outputs.estimates(self.clock.now(), est)

    def _round_may_close(self) -> bool:
        """Nothing awaited from a live neighbour, or the awaited rules' timeout passed
        (``FusionSchedule``: HS-CF links wait ``cf_timeout_s``, HS-CI ``ack_timeout_s``)."""
        awaiting = {p: r.value for p, r in self.estimator.round_awaiting().items()}
        wait = self.config.fusion.wait_s(awaiting, {p for p in awaiting if self._peer_alive(p)})
        opened = self._round_opened
        return opened is None or self.clock.monotonic() >= opened + wait

    def _peer_alive(self, peer: str) -> bool:
        link = self._links.get(peer)
        return link is not None and link.peer_alive

    # ------------------------------------------------------------------ health
    def _periodic_health(self) -> None:
        """Every ``HEALTH_PERIOD_S`` of node time: ``backlog`` (queue size, lidar scans
        waiting, held detections, ``lag_s`` = node time minus the SLAM watermark: what
        ``benchmarks/field.py`` watches), ``latency`` and ``link/<peer>`` (rule, why a
        link degraded)."""
        now = self.clock.monotonic()
        if self._next_health is not None and now < self._next_health:
            return
        self._next_health = now + HEALTH_PERIOD_S
        recorder = self.outputs.recorder
        if recorder is None:
            return
        est = self.estimator
        pending_scans = self.inputs.pending_scans
        stamp = self.clock.now()
        held = est.health()["held_detections"]
        backlog: dict[str, Any] = {
            "ok": True,
            "queue": self.events.qsize(),
            "slam_jobs_in_flight": self._jobs.in_flight if self._jobs else 0,
            "pending_scans": pending_scans,
            "held_detections": held,
            "watermark": est.watermark,
            "lag_s": stamp - est.watermark,
            "tracking_time": est.tracking.time,
            **dict(self.counts),
            **{f"estimator/{k}": v for k, v in est.counts.items()},
        }
        self.latency.forget_before(est.tracking.time)
        components = {"backlog": backlog, "latency": self.latency.flat()}
        for name, link in link_components(est.agent).items():
            components[name] = {**link, "peer_alive": self._peer_alive(name.split("/", 1)[1])}
        recorder.health(self.config.id, stamp, components)

    def health(self) -> dict[str, Any]:
        return {
            "robot": self.config.id,
            "queue": self.events.qsize(),
            "counts": dict(self.counts),
            "estimator": self.estimator.health(),
            "links": {peer: link.stats() for peer, link in self._links.items()},
            "degraded_links": {
                p: link.degraded for p, link in self.estimator.agent.links.items() if link.degraded
            },
            "rules": {peer: link.rule.value for peer, link in self.estimator.agent.links.items()},
            "error": repr(self.error) if self.error else "",
            "shutdown_problems": "; ".join(self.shutdown_problems),
        }
