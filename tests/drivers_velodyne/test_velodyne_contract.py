"""Contract: the emulator in its own process sends real UDP to the driver in this one.

Sim time is wall time in the emulator process (``velodyne_room_world.py``), so the
driver's injected clock is ``time.time`` here. Checks rates, point counts, geometry
against the room and the position packets' GPRMC.
"""

from __future__ import annotations

import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from test_velodyne_emulator import to_world
from velodyne_room_world import RoomWorld

from drivers.velodyne import PositionPacket, VelodyneDriver
from estimation.types import LidarScan

HERE = Path(__file__).parent
LISTEN_S = 1.5


@pytest.mark.slow
def test_emulator_process_to_driver_over_udp() -> None:
    scans: list[LidarScan] = []
    positions: list[PositionPacket] = []
    with VelodyneDriver("udp://127.0.0.1:0?position_port=0", clock=time.time) as driver:
        args = [str(driver.data_address[1]), str(driver.position_address[1]), "--duration", "5"]
        process = subprocess.Popen(
            [sys.executable, str(HERE / "velodyne_room_world.py"), *args],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, cwd=HERE.parents[1],
        )  # fmt: skip
        try:
            assert process.stdout is not None and process.stdout.readline().strip() == "ready"
            end = time.time() + LISTEN_S
            while time.time() < end:
                message = driver.recv(timeout=0.5)
                if isinstance(message, LidarScan):
                    scans.append(message)
                elif isinstance(message, PositionPacket):
                    positions.append(message)
            health = driver.health()
        finally:
            process.communicate(input="", timeout=10)
    assert process.returncode == 0
    assert health.rejected.total() == 0
    # ~10 Hz of sim time: 1.5 s gives 13-15 whole revolutions (first partial dropped)
    assert len(scans) >= 10
    gaps = np.diff([s.stamp for s in scans])
    np.testing.assert_allclose(gaps, np.round(gaps / 0.1) * 0.1, atol=2e-4)
    assert np.median(gaps) == pytest.approx(0.1, abs=2e-4)
    assert abs(scans[-1].stamp - time.time()) < 2.0
    assert health.packets >= 0.8 * 754 * LISTEN_S
    world = RoomWorld()
    for scan in scans:
        assert 28_900 <= len(scan.points) <= 28_970
        assert world.distance_to_surface(to_world(world, scan)).max() < 5e-3
    # 5 Hz position packets, GPRMC (5-decimal minutes, ~2 cm) at the robot: 1 m E, 0.5 m N
    assert len(positions) >= 5
    fix = positions[-1].gprmc
    assert fix is not None and fix.valid and fix.utc is not None
    assert abs(fix.utc.timestamp() - positions[-1].stamp) < 0.02
    lat0 = math.radians(world.datum.latitude_deg)
    assert (fix.latitude_deg - world.datum.latitude_deg) * 111_132 == pytest.approx(0.5, abs=0.02)
    east = (fix.longitude_deg - world.datum.longitude_deg) * 111_320 * math.cos(lat0)
    assert east == pytest.approx(1.0, abs=0.02)
