"""The reference's input built while a robot runs (field/reference_feed.py): the worker
process writes it when closed, a worker that fails is reported and writes nothing, and
``solve`` prefers a written input to re-decoding the log. That the input equals the
one rebuilt from the log is checked end to end (tests/field/test_sim_e2e.py)."""

from __future__ import annotations

import threading
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from estimation.slam.base import SlamError
from estimation.types import (
    LIDAR_POINT_DTYPE,
    GpsFix,
    ImuSample,
    LidarScan,
    TargetDetection,
    WheelOdometry,
)
from field.config import load_robot_config
from field.reference import ReferenceInputBuilder, saved_input
from field.reference_feed import BATCH, REFERENCE_INPUT, ReferenceFeed, input_source

CONFIGS = Path(__file__).resolve().parents[2] / "launch_configs"


def _config(**slam: object):
    config = load_robot_config(CONFIGS / "husky2.yaml")  # wheel_gps: needs a datum
    return config.model_copy(update={"slam": config.slam.model_copy(update=slam)})


def _standing_still(config, seconds: float = 3.0) -> list[object]:
    """A robot standing at the datum: IMU 200 Hz, wheels 50 Hz, GPS 10 Hz, two detections."""
    datum = config.slam.datum
    values: list[object] = []
    for i in range(1, round(seconds / 0.005) + 1):
        t = i * 0.005
        values.append(ImuSample(t, np.zeros(3), np.array([0.0, 0.0, 9.81])))
        if i % 4 == 0:
            values.append(WheelOdometry(t, 0.0, 0.0, 0.0, 0.0))
        if i % 20 == 0:
            fix = (datum.latitude_deg, datum.longitude_deg, datum.altitude_m)
            values.append(GpsFix(t, *fix, np.diag([0.25, 0.25, 1.0])))
        if i in (300, 500):
            values.append(TargetDetection.create(t, "t1", [-2.0, 1.0], 0.04 * np.eye(2)))
    return values


def test_the_worker_builds_what_this_process_builds_from_the_same_values(
    tmp_path: Path,
) -> None:
    config = _config()
    values = _standing_still(config)
    feed = ReferenceFeed(config, tmp_path / REFERENCE_INPUT)
    assert input_source(tmp_path) == "log"
    for value in values:
        feed.feed(value)
    assert feed.close(timeout=60.0) is None and feed.fed == len(values)
    assert input_source(tmp_path) == "live"
    assert not (tmp_path / (REFERENCE_INPUT + ".partial")).exists()
    saved = saved_input(tmp_path)
    builder = ReferenceInputBuilder(config)
    for value in values:
        builder.add(value)
    here = builder.result()
    assert saved is not None
    (robot, dt, q), (expected, *_) = saved, here
    assert robot.robot_id == config.id
    assert (dt, q) == (config.tracking.dt_s, config.tracking.process_noise)
    assert [d.stamp for d in robot.detections] == [1.5, 2.5]  # both inside SLAM's data
    assert [d.stamp for d in expected.detections] == [1.5, 2.5]
    assert robot.graph.pose_keys == expected.graph.pose_keys
    assert len(robot.graph.factors) == len(expected.graph.factors) > 40  # odometry, GPS
    assert robot.graph.values.equals(expected.graph.values, 1e-12)


def test_a_worker_that_fails_is_reported_and_writes_nothing(tmp_path: Path) -> None:
    feed = ReferenceFeed(_config(datum=None), tmp_path / REFERENCE_INPUT)  # engine: no datum
    problem = feed.close(timeout=60.0)
    assert problem is not None and "exited with code 1" in problem and REFERENCE_INPUT in problem
    assert "rebuild it from the log" in problem
    assert input_source(tmp_path) == "log" and saved_input(tmp_path) is None


def test_values_fed_after_the_worker_died_are_not_queued(tmp_path: Path) -> None:
    feed = ReferenceFeed(_config(datum=None), tmp_path / REFERENCE_INPUT)
    feed._process.join(60.0)  # it fails at start-up
    assert feed._process.exitcode == 1
    detection = TargetDetection.create(1.0, "t1", [1.0, 2.0], np.eye(2))
    for _ in range(3 * BATCH):
        feed.feed(detection)
    assert feed.fed == BATCH  # the first batch found the worker gone; nothing since
    assert feed.close(timeout=5.0) is not None


def test_abort_stops_the_worker_without_an_input(tmp_path: Path) -> None:
    feed = ReferenceFeed(_config(), tmp_path / REFERENCE_INPUT)
    feed.abort()
    assert not feed._process.is_alive()
    assert input_source(tmp_path) == "log"


def test_a_file_that_is_not_a_reference_input_is_refused(tmp_path: Path) -> None:
    (tmp_path / REFERENCE_INPUT).write_bytes(b"\x80\x05N.")  # pickle of None
    with pytest.raises(ValueError, match="not a reference input"):
        saved_input(tmp_path)


def test_close_returns_when_the_worker_died_with_values_still_queued(tmp_path: Path) -> None:
    """Values beyond a pipe's buffer, queued for a worker that then died: ``close`` must not
    wait for them to be written (nobody reads them), and says what happened."""
    feed = ReferenceFeed(_config(datum=None), tmp_path / REFERENCE_INPUT)  # dies at start-up
    for _ in range(BATCH):  # one batch of about 40 MB, queued while the worker starts
        feed.feed(LidarScan(0.1, np.zeros(30000, dtype=LIDAR_POINT_DTYPE)))
    problems: list[str | None] = []
    closer = threading.Thread(target=lambda: problems.append(feed.close(30.0)), daemon=True)
    closer.start()
    closer.join(90.0)
    assert not closer.is_alive(), "close() hung on the dead worker's pipe"
    assert problems[0] is not None and "exited with code 1" in problems[0]


def test_a_measurement_the_engine_refuses_is_skipped_and_counted_as_live(
    capsys: pytest.CaptureFixture[str],
) -> None:
    """As ``RobotEstimator.ingest`` does: a measurement the engine refuses (``SlamError``;
    the GTSAM engines count their own errors and return False instead) does not end the
    input."""
    config = _config()
    builder = ReferenceInputBuilder(config)
    engine = builder._engine
    refused = ImuSample(0.5, np.zeros(3), np.array([0.0, 0.0, 9.81]))

    def ingest(value: object) -> bool:
        if value is refused:
            raise SlamError("refused")
        return engine.ingest(value)

    builder._engine = SimpleNamespace(  # type: ignore[assignment]
        ingest=ingest, trajectory=engine.trajectory, export_graph=engine.export_graph
    )
    values = _standing_still(config, seconds=3.0)
    for value in [*values[:50], refused, *values[50:]]:
        builder.add(value)
    assert builder.rejected == 1
    robot, *_ = builder.result()
    assert [d.stamp for d in robot.detections] == [1.5, 2.5]
    assert "refused 1 measurements" in capsys.readouterr().err
