"""The reference's input built while a robot runs (field/reference_feed.py): the worker
process writes it when closed, a worker that fails is reported and writes nothing, and
``solve`` prefers a written input to re-decoding the log. That the input equals the
one rebuilt from the log is checked end to end (tests/field/test_sim_e2e.py)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from estimation.types import TargetDetection
from field.config import load_robot_config
from field.reference import saved_input
from field.reference_feed import REFERENCE_INPUT, ReferenceFeed, input_source

CONFIGS = Path(__file__).resolve().parents[2] / "launch_configs"
DATUM = {"latitude_deg": 45.0, "longitude_deg": 7.0}


def _config(**slam: object):
    config = load_robot_config(CONFIGS / "husky2.yaml")  # wheel_gps: needs a datum
    return config.model_copy(update={"slam": config.slam.model_copy(update=slam)})


def test_the_worker_writes_what_it_was_fed_when_closed(tmp_path: Path) -> None:
    config = _config(datum=load_robot_config(CONFIGS / "husky2.yaml").slam.datum or DATUM)
    feed = ReferenceFeed(config, tmp_path / REFERENCE_INPUT)
    assert input_source(tmp_path) == "log"
    detection = TargetDetection.create(1.0, "t1", [1.0, 2.0], np.eye(2))
    feed.feed(detection)
    assert feed.close(timeout=60.0) is None and feed.fed == 1
    assert input_source(tmp_path) == "live"
    saved = saved_input(tmp_path)
    assert saved is not None
    robot, dt, q = saved
    assert robot.robot_id == config.id
    assert (dt, q) == (config.tracking.dt_s, config.tracking.process_noise)
    assert list(robot.detections) == []  # no SLAM data yet: no pose at its stamp
    assert not (tmp_path / (REFERENCE_INPUT + ".partial")).exists()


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
    feed.feed(TargetDetection.create(1.0, "t1", [1.0, 2.0], np.eye(2)))
    assert feed.fed == 0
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
