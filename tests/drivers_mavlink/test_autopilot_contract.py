"""Contract: the emulator in its own process, the driver here, over real UDP and TCP.

Checks that rate requests are honoured (measured rates), that fixes and IMU samples
agree with the parked robot's truth within the noise, that emulator-side faults are
counted and never delivered, that refused interval requests fall back to stream
requests, and that a .tlog written during the run replays to identical values.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from mavlink_world import DATUM, POSITION, YAW

from drivers.autopilot import Autopilot
from drivers.tlog_capture import summarize
from estimation.types import GpsFix, ImuSample

SCRIPT = Path(__file__).with_name("mavlink_world.py")
REPO = Path(__file__).resolve().parents[2]
RATES = {"HIGHRES_IMU": 50.0, "ATTITUDE_QUATERNION": 20.0, "GPS_RAW_INT": 5.0}


class EmulatorProcess:
    def __init__(self, *args: str) -> None:
        env = dict(os.environ, PYTHONPATH=str(REPO))
        self.proc = subprocess.Popen(
            [sys.executable, str(SCRIPT), *args], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
            text=True, env=env,
        )  # fmt: skip
        assert self.proc.stdout is not None
        self.tcp_port = json.loads(self.proc.stdout.readline())["tcp_port"]

    def command(self, line: str) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.command("quit")
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


def collect(link: Autopilot, seconds: float) -> list[GpsFix | ImuSample]:
    values = []
    end = time.monotonic() + seconds
    while (remaining := end - time.monotonic()) > 0:
        value = link.recv(timeout=remaining)
        if value is not None:
            values.append(value)
    return values


def fix_to_enu(fix: GpsFix) -> np.ndarray:
    """Spherical small-offset inverse, independent of the emulator's ellipsoidal one."""
    r = 6371000.0
    north = math.radians(fix.latitude_deg - DATUM.latitude_deg) * r
    east = math.radians(fix.longitude_deg - DATUM.longitude_deg) * r
    east *= math.cos(math.radians(DATUM.latitude_deg))
    return np.array([east, north, fix.altitude_m - DATUM.altitude_m])


@pytest.fixture(params=["udp", "tcp"])
def live(
    request: pytest.FixtureRequest, tmp_path: Path
) -> Iterator[tuple[Autopilot, EmulatorProcess, Path]]:
    tlog = tmp_path / "run.tlog"
    if request.param == "udp":
        link = Autopilot("udpin:127.0.0.1:0", time.monotonic, heartbeat_timeout=1.5,
                         tlog_path=tlog)  # fmt: skip
        emulator = EmulatorProcess("--udp-port", str(link.local_address[1]))
    else:
        emulator = EmulatorProcess("--tcp")
        link = Autopilot(f"tcp:127.0.0.1:{emulator.tcp_port}", time.monotonic,
                         heartbeat_timeout=1.5, tlog_path=tlog)  # fmt: skip
    try:
        link.wait_heartbeat(timeout=5.0)
        yield link, emulator, tlog
    finally:
        link.close()
        emulator.stop()


def test_rates_truth_faults_heartbeat_and_replay(
    live: tuple[Autopilot, EmulatorProcess, Path],
) -> None:
    link, emulator, tlog = live
    results = link.request_message_rates(RATES)
    assert {r.outcome for r in results.values()} == {"accepted"}
    collect(link, 0.3)  # let the new rates settle
    t0 = time.monotonic()
    values = collect(link, 2.0)
    span = time.monotonic() - t0
    imu = [v for v in values if isinstance(v, ImuSample)]
    fixes = [v for v in values if isinstance(v, GpsFix)]
    assert len(imu) / span == pytest.approx(50.0, rel=0.2)  # only HIGHRES_IMU after precedence
    assert len(fixes) / span == pytest.approx(5.0, rel=0.3)
    enu = np.array([fix_to_enu(f) for f in fixes])
    sigma = np.sqrt(np.diag(fixes[0].position_covariance))
    np.testing.assert_allclose(sigma, [0.8, 0.8, 1.5])
    assert np.all(np.abs(enu - POSITION) < 5 * sigma)
    acc = np.mean([s.linear_acceleration for s in imu], axis=0)
    np.testing.assert_allclose(acc, [0, 0, 9.80665], atol=0.25)  # bias sigma 0.05 m/s^2
    yaws = [2 * math.atan2(s.orientation_xyzw[2], s.orientation_xyzw[3]) for s in imu[5:]]
    assert np.mean(yaws) == pytest.approx(YAW, abs=0.01)
    stamps = [v.stamp for v in values]
    assert stamps[-1] - stamps[0] == pytest.approx(span, abs=0.3)  # autopilot time, mapped

    emulator.command("garbage 40")
    emulator.command("corrupt 3")
    emulator.command("drop 2")
    emulator.command("gps off")
    emulator.command("heartbeat off")
    faulty = collect(link, 2.2)
    health = link.health()
    assert health.rejected.get("garbage", 0) >= 1 and health.rejected.get("crc", 0) >= 1
    assert health.seq_gaps >= 1 and health.lost_messages >= 5
    assert health.rejected.get("gps_no_fix", 0) >= 5
    settled = [v for v in faulty if v.stamp > faulty[0].stamp + 0.5]
    assert settled and not any(isinstance(v, GpsFix) for v in settled)
    assert not health.heartbeat_ok and health.heartbeat_losses == 1
    assert len(faulty) > 50  # measurements keep flowing without heartbeats
    link.close()

    with Autopilot(str(tlog), clock=None) as replay:
        replayed = []
        while (value := replay.recv()) is not None:
            replayed.append(value)
    live_values = values + faulty
    assert len(replayed) >= len(live_values) > 100
    for got, want in zip(replayed[-len(live_values):], live_values, strict=True):
        assert type(got) is type(want) and got.stamp == want.stamp
        if isinstance(want, GpsFix):
            assert (got.latitude_deg, got.longitude_deg) == (want.latitude_deg, want.longitude_deg)
        else:
            np.testing.assert_array_equal(got.linear_acceleration, want.linear_acceleration)
            np.testing.assert_array_equal(got.orientation_xyzw, want.orientation_xyzw)
    summary = summarize(tlog)
    assert summary.counts["HIGHRES_IMU"] >= len(imu)
    assert summary.decoded["GpsFix"] == sum(isinstance(v, GpsFix) for v in replayed)
    assert summary.rejected["gps_no_fix"] >= 5
    assert summary.rates()["HIGHRES_IMU"] == pytest.approx(50.0, rel=0.3)


def test_refused_interval_falls_back_to_stream_requests() -> None:
    link = Autopilot("udpin:127.0.0.1:0", time.monotonic)
    emulator = EmulatorProcess("--udp-port", str(link.local_address[1]), "--refuse-interval")
    try:
        link.wait_heartbeat(timeout=5.0)
        results = link.request_message_rates({"GPS_RAW_INT": 8.0, "ATTITUDE": 4.0})
        assert {r.outcome for r in results.values()} == {"stream_fallback"}
        assert {r.ack_result for r in results.values()} == {3}  # MAV_RESULT_UNSUPPORTED
        collect(link, 0.3)
        t0 = time.monotonic()
        fixes = [v for v in collect(link, 1.5) if isinstance(v, GpsFix)]
        assert len(fixes) / (time.monotonic() - t0) == pytest.approx(8.0, rel=0.3)
    finally:
        link.close()
        emulator.stop()
