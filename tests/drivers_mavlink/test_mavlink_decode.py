"""Pure conversions of drivers.mavlink_decode against hand-computed values.

Messages are built with pymavlink's encoder with known field values and parsed back
through a pymavlink parser, so the decoder sees exactly what the driver would.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from drivers import mavlink_decode as dec


def roundtrip(msg: object, *, v1: bool = False) -> object:
    """Pack with pymavlink's encoder, parse with a separate pymavlink parser."""
    sender = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    frame = msg.pack(sender, force_mavlink1=v1)  # type: ignore[attr-defined]
    parsed = mavlink2.MAVLink(None).parse_char(frame)
    assert parsed is not None and parsed.get_type() == msg.get_type()  # type: ignore[attr-defined]
    return parsed


ENC = mavlink2.MAVLink(None)


def gps_raw(fix_type: int = 3, eph: int = 150, epv: int = 300, h_acc: int = 0, v_acc: int = 0,
            alt_ellipsoid: int = 0, satellites: int = 9) -> object:  # fmt: skip
    return ENC.gps_raw_int_encode(
        1_700_000_000_000_000, fix_type, 473977000, -85456000, 488000, eph, epv, 120, 9000,
        satellites, alt_ellipsoid, h_acc, v_acc, 0, 0, 0,
    )  # fmt: skip


def test_frame_conversions_match_hand_values() -> None:
    np.testing.assert_array_equal(dec.ned_to_enu([1, 2, 3]), [2, 1, -3])
    np.testing.assert_array_equal(dec.frd_to_flu([1, 2, 3]), [1, -2, -3])


def test_gps_covariance_from_h_acc_v_acc_on_a_v2_frame() -> None:
    fix = dec.gps_fix(roundtrip(gps_raw(h_acc=1500, v_acc=2500, alt_ellipsoid=535000)), 4.0)
    np.testing.assert_allclose(fix.position_covariance, np.diag([2.25, 2.25, 6.25]))
    assert fix.latitude_deg == pytest.approx(47.3977, abs=1e-12)
    assert fix.longitude_deg == pytest.approx(-8.5456, abs=1e-12)
    assert fix.altitude_m == pytest.approx(535.0)  # ellipsoid height preferred
    assert (fix.stamp, fix.fix_type, fix.satellites) == (4.0, 3, 9)


def test_gps_covariance_falls_back_to_dops_on_v1_and_truncated_v2() -> None:
    v1 = roundtrip(gps_raw(h_acc=1500, v_acc=2500), v1=True)  # v1 carries no extensions
    np.testing.assert_allclose(dec.gps_covariance(v1)[0], np.diag([2.25, 2.25, 9.0]))
    assert dec.gps_covariance(v1)[1] == "approximated"
    truncated = gps_raw()
    frame = truncated.pack(mavlink2.MAVLink(None))  # type: ignore[attr-defined]
    assert frame[1] == 30  # zero extensions stripped on the wire (5.1)
    parsed = roundtrip(truncated)
    np.testing.assert_allclose(dec.gps_covariance(parsed, gps_uere=2.0)[0], np.diag([9, 9, 36]))
    assert dec.gps_fix(parsed, 0.0).altitude_m == pytest.approx(488.0)  # MSL when no ellipsoid


def test_gps_unknown_accuracy_and_sentinels() -> None:
    fix = dec.gps_fix(roundtrip(gps_raw(eph=0xFFFF, satellites=0xFF)), 0.0)
    assert np.all(np.isnan(fix.position_covariance))
    assert fix.satellites == 0
    assert dec.gps_fix(roundtrip(gps_raw(fix_type=2)), 0.0).fix_type == 2
    with pytest.raises(dec.DecodeError) as err:
        dec.gps_fix(roundtrip(gps_raw(fix_type=1)), 0.0)
    assert err.value.reason == "gps_no_fix"


def test_scaled_and_raw_imu_units_and_axes() -> None:
    # FRD at rest reads -1 g on z; 100 mrad/s about FRD y is -0.1 rad/s about FLU y.
    for msg in (
        ENC.scaled_imu2_encode(1000, 500, 0, -1000, 0, 100, -200, 0, 0, 0),
        ENC.raw_imu_encode(1000, 500, 0, -1000, 0, 100, -200, 0, 0, 0),
    ):
        gyro, acc = dec.imu_vectors(roundtrip(msg))
        np.testing.assert_allclose(acc, [4.903325, 0.0, 9.80665])
        np.testing.assert_allclose(gyro, [0.0, -0.1, 0.2])


def test_highres_imu_is_si_and_needs_updated_fields() -> None:
    msg = ENC.highres_imu_encode(5, 0.5, 0.25, -9.8, 0.01, 0.02, 0.03, 0, 0, 0, 0, 0, 0, 0, 0x3F)
    gyro, acc = dec.imu_vectors(roundtrip(msg))
    np.testing.assert_allclose(acc, [0.5, -0.25, 9.8], rtol=1e-6)
    np.testing.assert_allclose(gyro, [0.01, -0.02, -0.03], rtol=1e-6)
    stale = ENC.highres_imu_encode(5, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0x1C0)
    with pytest.raises(dec.DecodeError):
        dec.imu_vectors(roundtrip(stale))


def test_attitude_to_enu_flu_hand_values() -> None:
    s = math.sqrt(0.5)
    north = dec.attitude_orientation(roundtrip(ENC.attitude_encode(0, 0, 0, 0, 0, 0, 0)))
    np.testing.assert_allclose(north, [0, 0, s, s], atol=1e-7)  # NED yaw 0 = ENU yaw 90°
    east = dec.attitude_orientation(roundtrip(ENC.attitude_encode(0, 0, 0, math.pi / 2, 0, 0, 0)))
    np.testing.assert_allclose(east, [0, 0, 0, 1], atol=1e-7)
    rolled = ENC.attitude_encode(0, 0.2, 0, math.pi / 2, 0, 0, 0)  # right wing down, facing east
    np.testing.assert_allclose(
        dec.attitude_orientation(roundtrip(rolled)), [math.sin(0.1), 0, 0, math.cos(0.1)], atol=1e-7
    )


def test_attitude_quaternion_agrees_with_euler() -> None:
    roll, pitch, yaw = 0.1, -0.3, 2.5
    R = dec._euler_ned_matrix(roll, pitch, yaw)
    q_xyzw = dec._matrix_to_quaternion_xyzw(R)
    msg = ENC.attitude_quaternion_encode(0, q_xyzw[3], *q_xyzw[:3], 0, 0, 0)
    from_quat = dec.attitude_orientation(roundtrip(msg))
    euler = ENC.attitude_encode(0, roll, pitch, yaw, 0, 0, 0)
    from_euler = dec.attitude_orientation(roundtrip(euler))
    np.testing.assert_allclose(from_quat, from_euler, atol=1e-6)


def test_imu_covariances_follow_mavros_parameters() -> None:
    cov = dec.ImuCovariances()
    np.testing.assert_allclose(cov.angular_velocity(), np.eye(3) * math.radians(0.02) ** 2)
    np.testing.assert_allclose(cov.linear_acceleration(), np.eye(3) * 9e-8)
    assert dec.ImuCovariances(orientation_stdev=0.0).orientation() is None
    sample = dec.imu_sample(roundtrip(ENC.raw_imu_encode(9, 0, 0, -1000, 0, 0, 0, 0, 0, 0)),
                            1.5, None, cov)  # fmt: skip
    assert sample.orientation_xyzw is None and sample.orientation_covariance is None
    assert sample.stamp == 1.5


def test_time_mapper_policies() -> None:
    mapper = dec.TimeMapper()
    assert mapper.to_local(1_000_000) is None and mapper.source == "receipt"
    mapper.on_system_time(1_700_000_010_000_000, 10_000, received_at=110.2)
    mapper.on_system_time(1_700_000_011_000_000, 11_000, received_at=111.05)  # less latency
    assert mapper.to_local(12_000_000) == pytest.approx(112.05)
    assert mapper.to_local(1_700_000_012_000_000) == pytest.approx(112.05)  # Unix µs
    # TIMESYNC: sent at 200.0, autopilot at 99.9 s, back at 200.2 -> offset 200.1 - 99.9
    assert mapper.on_timesync_reply(99_900_000_000, 200_000_000_000, received_at=200.2)
    assert mapper.source == "timesync"
    assert mapper.to_local(100_000_000) == pytest.approx(200.2)
    assert not mapper.on_timesync_reply(1, 100_000_000_000, received_at=200.2)  # rtt 100 s
    mapper.on_system_time(0, 500, received_at=300.0)  # boot time went back: reboot
    assert mapper.source == "system_time"
    assert mapper.to_local(1_000_000) == pytest.approx(300.5)
