"""WGS-84 geodetic <-> ECEF <-> ENU against known values (estimation/geodesy.py)."""

from __future__ import annotations

import numpy as np
import pytest

from estimation.geodesy import (
    WGS84_A,
    WGS84_B,
    GeodesyError,
    LocalTangentPlane,
    ecef_to_geodetic,
    geodetic_to_ecef,
)


@pytest.mark.parametrize(
    ("lat", "lon", "alt", "expected"),
    [
        (0.0, 0.0, 0.0, (WGS84_A, 0.0, 0.0)),
        (0.0, 90.0, 0.0, (0.0, WGS84_A, 0.0)),
        (0.0, 180.0, 10.0, (-WGS84_A - 10.0, 0.0, 0.0)),
        (90.0, 0.0, 0.0, (0.0, 0.0, WGS84_B)),
        (-90.0, 45.0, 100.0, (0.0, 0.0, -WGS84_B - 100.0)),
    ],
)
def test_ecef_of_axis_points(lat: float, lon: float, alt: float, expected: tuple) -> None:
    np.testing.assert_allclose(geodetic_to_ecef(lat, lon, alt), expected, atol=1e-6)


def test_polar_radius_is_the_published_value() -> None:
    # TR8350.2 table 3.3: semi-minor axis b = 6356752.3142 m.
    assert abs(WGS84_B - 6356752.3142) < 1e-4


def test_round_trip_over_the_globe() -> None:
    rng = np.random.default_rng(3)
    lat = rng.uniform(-89.999, 89.999, 500)
    lon = rng.uniform(-180.0, 180.0, 500)
    alt = rng.uniform(-500.0, 9000.0, 500)
    lat2, lon2, alt2 = ecef_to_geodetic(geodetic_to_ecef(lat, lon, alt))
    np.testing.assert_allclose(lat2, lat, atol=1e-10)
    np.testing.assert_allclose(lon2, lon, atol=1e-10)
    np.testing.assert_allclose(alt2, alt, atol=1e-6)


def test_round_trip_at_the_pole() -> None:
    lat, _lon, alt = ecef_to_geodetic(geodetic_to_ecef(90.0, 0.0, 25.0))
    assert lat == pytest.approx(90.0)
    assert alt == pytest.approx(25.0, abs=1e-6)


def test_enu_scale_matches_published_degree_lengths() -> None:
    # Published WGS-84 lengths at the equator: 1° of latitude = 110 574 m,
    # 1° of longitude = 111 319.491 m (= a·π/180). Small steps make chord = arc.
    ltp = LocalTangentPlane(0.0, 0.0, 0.0)
    north = ltp.to_enu(0.001, 0.0, 0.0)
    east = ltp.to_enu(0.0, 0.001, 0.0)
    assert north[1] * 1000.0 == pytest.approx(110574.0, abs=1.0)
    assert abs(north[0]) < 1e-9
    assert east[0] * 1000.0 == pytest.approx(111319.491, abs=0.01)


def test_enu_axes_at_a_mid_latitude_datum() -> None:
    ltp = LocalTangentPlane(47.3977, 8.5456, 488.0)
    np.testing.assert_allclose(ltp.to_enu(47.3977, 8.5456, 588.0), [0.0, 0.0, 100.0], atol=1e-6)
    rot = ltp.rotation
    np.testing.assert_allclose(rot @ rot.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(rot) == pytest.approx(1.0)
    # A point 50 m east and 30 m north comes back exactly and preserves distance.
    enu = np.array([50.0, 30.0, -1.5])
    lat, lon, alt = ltp.to_geodetic(enu)
    np.testing.assert_allclose(ltp.to_enu(lat, lon, alt), enu, atol=1e-6)
    chord = geodetic_to_ecef(lat, lon, alt) - ltp.origin_ecef
    assert np.linalg.norm(chord) == pytest.approx(np.linalg.norm(enu), abs=1e-6)
    assert lat > 47.3977 and lon > 8.5456


def test_from_datum_accepts_duck_typed_origin() -> None:
    class Datum:
        latitude_deg = 40.0
        longitude_deg = -3.0
        altitude_m = 650.0

    ltp = LocalTangentPlane.from_datum(Datum())
    np.testing.assert_allclose(ltp.to_enu(40.0, -3.0, 650.0), np.zeros(3), atol=1e-6)


def test_covariance_rotation_preserves_trace() -> None:
    ltp = LocalTangentPlane(-33.9, 151.2, 40.0)
    cov = np.diag([1.0, 2.0, 3.0])
    enu_cov = ltp.covariance_to_enu(cov)
    assert np.trace(enu_cov) == pytest.approx(6.0)
    np.testing.assert_allclose(enu_cov, enu_cov.T, atol=1e-12)


@pytest.mark.parametrize(
    ("lat", "lon", "alt"), [(91.0, 0.0, 0.0), (float("nan"), 0.0, 0.0), (0.0, 0.0, np.inf)]
)
def test_bad_input_is_a_typed_error(lat: float, lon: float, alt: float) -> None:
    with pytest.raises(GeodesyError):
        geodetic_to_ecef(lat, lon, alt)
