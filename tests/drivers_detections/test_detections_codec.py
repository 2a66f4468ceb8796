"""Detections wire codec: golden bytes, round trips, and rejection of bad messages."""

from __future__ import annotations

import json

import numpy as np
import pytest

from drivers.detections import DetectionDecodeError, decode, encode, parse_url
from estimation.types import TargetDetection

#: Hand-written version-1 message (the format in drivers/detections.py's docstring).
GOLDEN = (
    b'{"version":1,"robot":"husky1","target_id":"t3","stamp":12.5,'
    b'"relative_position":[1.25,-0.5],"covariance":[[0.09,0.01],[0.01,0.16]]}'
)


def test_golden_bytes_decode() -> None:
    robot, det = decode(GOLDEN)
    assert robot == "husky1"
    assert det.target_id == "t3" and det.stamp == 12.5
    np.testing.assert_array_equal(det.relative_position, [1.25, -0.5])
    np.testing.assert_array_equal(det.covariance, [[0.09, 0.01], [0.01, 0.16]])


def test_encode_matches_golden_and_round_trips() -> None:
    det = TargetDetection.create(12.5, "t3", [1.25, -0.5], [[0.09, 0.01], [0.01, 0.16]])
    assert encode("husky1", det) == GOLDEN
    rng = np.random.default_rng(1)
    for _ in range(50):
        A = rng.normal(size=(2, 2))
        det = TargetDetection.create(rng.uniform(0, 1e6), "tx", rng.normal(size=2) * 30,
                                     A @ A.T + 0.01 * np.eye(2))
        robot, back = decode(encode("r2", det))
        assert robot == "r2" and back.stamp == det.stamp
        np.testing.assert_array_equal(back.relative_position, det.relative_position)
        np.testing.assert_array_equal(back.covariance, det.covariance)


def _mutated(**changes: object) -> bytes:
    message = json.loads(GOLDEN)
    for key, value in changes.items():
        if value is KeyError:
            del message[key]
        else:
            message[key] = value
    return json.dumps(message).encode()


@pytest.mark.parametrize(
    ("payload", "reason"),
    [
        (b"", "malformed"),
        (b"\xff\xfe", "malformed"),
        (GOLDEN[:-7], "malformed"),
        (b"[1, 2]", "malformed"),
        (_mutated(version=2), "unknown_version"),
        (_mutated(version=KeyError), "unknown_version"),
        (_mutated(stamp=KeyError), "bad_fields"),
        (_mutated(extra=1), "bad_fields"),
        (_mutated(stamp="12.5"), "bad_type"),
        (_mutated(stamp=True), "bad_type"),
        (_mutated(target_id=""), "bad_type"),
        (_mutated(relative_position=[1.0]), "bad_shape"),
        (_mutated(covariance=[[1.0, 0.0]]), "bad_shape"),
        (GOLDEN.replace(b"1.25", b"NaN"), "not_finite"),
        (GOLDEN.replace(b"0.16", b"Infinity"), "not_finite"),
        (_mutated(covariance=[[1.0, 2.0], [2.0, 1.0]]), "not_positive_definite"),
        (_mutated(covariance=[[1.0, 0.1], [0.0, 1.0]]), "not_positive_definite"),
        (_mutated(covariance=[[0.0, 0.0], [0.0, 0.0]]), "not_positive_definite"),
        (b" " * 5000, "too_large"),
    ],
)
def test_bad_messages_are_rejected_with_a_reason(payload: bytes, reason: str) -> None:
    with pytest.raises(DetectionDecodeError) as info:
        decode(payload)
    assert info.value.reason == reason


def test_sim_detector_bytes_decode_with_the_driver() -> None:
    """The emulator encodes independently (plain json); both must agree on the contract."""
    from sim_hw.detector import encode as sim_encode

    R = np.array([[0.16, 0.02], [0.02, 0.12]])
    payload = sim_encode("husky2", "t5", 3.5, np.array([-4.0, 0.25]), R)
    robot, det = decode(payload)
    assert (robot, det.target_id, det.stamp) == ("husky2", "t5", 3.5)
    np.testing.assert_array_equal(det.covariance, R)
    assert payload == encode("husky2", det)


def test_url_parsing() -> None:
    key, listen, connect = parse_url(
        "zenoh:fleet/husky1/detections?connect=tcp/127.0.0.1:7447&connect=tcp/127.0.0.1:7448"
    )
    assert key == "fleet/husky1/detections" and listen == []
    assert connect == ["tcp/127.0.0.1:7447", "tcp/127.0.0.1:7448"]
    for bad in ("udp:fleet/x", "zenoh:/fleet/x?connect=tcp/1.2.3.4:1", "zenoh:fleet/x",
                "zenoh:fleet/x?conect=tcp/127.0.0.1:1"):
        with pytest.raises(ValueError):
            parse_url(bad)
