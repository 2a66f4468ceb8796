"""A300 skid-steer kinematics (reference/hardware-protocols.md section 2.3)."""

import math

import pytest

from drivers.kinematics import A300, SkidSteerKinematics


def test_a300_parameters() -> None:
    assert A300.wheel_radius == 0.1625
    assert A300.track == pytest.approx(0.562 * 1.75)
    assert A300.wheels_per_side == 2


@pytest.mark.parametrize(("v", "omega"), [(0.0, 0.0), (1.0, 0.0), (0.0, 1.0), (-0.7, 0.4)])
def test_round_trip(v: float, omega: float) -> None:
    left, right = A300.wheel_speeds(v, omega)
    assert A300.body_velocity(left, right) == pytest.approx((v, omega))


def test_straight_and_spin_in_place() -> None:
    left, right = A300.wheel_speeds(0.65, 0.0)
    assert left == pytest.approx(4.0) and right == pytest.approx(4.0)
    left, right = A300.wheel_speeds(0.0, 1.0)
    assert left == pytest.approx(-right)
    assert right == pytest.approx(0.5 * 0.9835 / 0.1625)


def test_odometry_from_travel() -> None:
    odo = A300.odometry(3.0, 2 * math.pi, 4 * math.pi, 1.0, 2.0)
    assert odo.stamp == 3.0
    assert odo.left_travel_m == pytest.approx(2 * math.pi * 0.1625)
    assert odo.right_travel_m == pytest.approx(4 * math.pi * 0.1625)
    assert odo.v == pytest.approx(1.5 * 0.1625)
    assert odo.omega == pytest.approx(0.1625 / 0.9835)


def test_rejects_bad_geometry() -> None:
    with pytest.raises(ValueError):
        SkidSteerKinematics(wheel_radius=0.0)
