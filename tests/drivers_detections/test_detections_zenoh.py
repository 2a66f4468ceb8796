"""Contract: sim_hw detector -> Zenoh (loopback, another process) -> DetectionBus.

The child process builds a small world, runs the detector emulator on a Zenoh peer
session that listens on a free loopback port and slips malformed payloads in
between; the parent's driver must deliver every valid detection and count, never
deliver, the bad ones. Both sessions are closed.
"""

from __future__ import annotations

import subprocess
import sys
import textwrap
import time

import numpy as np

from drivers.detections import DetectionBus
from sim_hw.runner import free_port

CHILD = textwrap.dedent(
    """
    import sys, zenoh
    import numpy as np
    from drivers.zenoh_config import zenoh_config
    from sim_hw.detector import ZenohDetector
    from sim_hw.geometry import Scene
    from sim_hw.sensors import RelativePositionNoise
    from sim_hw.world import RobotSetup, TargetSetup, World

    endpoint = sys.argv[1]
    world = World(Scene(), [RobotSetup("husky1", 2.0, 1.0)],
                  [TargetSetup("t1", (0.0, 0.0, 0.0, 0.0)),
                   TargetSetup("t2", (50.0, 0.0, 0.0, 0.0))], process_noise=0.0)
    noise = RelativePositionNoise(np.diag([1e-4, 4e-4]), range_m=10.0)
    BAD = [b"not json", b'{"version":9}',
           b'{"version":1,"robot":"husky1","target_id":"t1","stamp":NaN,'
           b'"relative_position":[0,0],"covariance":[[1,0],[0,1]]}',
           b'{"version":1,"robot":"husky1","target_id":"t1","stamp":1.0,'
           b'"relative_position":[0,0],"covariance":[[1,3],[3,1]]}']
    with zenoh.open(zenoh_config(listen=[endpoint])) as session:
        detector = ZenohDetector(session, world, "husky1", noise=noise, rate_hz=10.0, seed=5)
        raw = session.declare_publisher("fleet/husky1/detections")
        print("ready", flush=True)
        assert sys.stdin.readline().strip() == "go"
        for k in range(40):
            t = 0.1 * k
            world.step(t)
            detector.step(t)
            if k % 10 == 5:
                for payload in BAD:
                    raw.put(payload)
        print(f"sent {detector.emulator.sent}", flush=True)
        sys.stdin.readline()  # parent done
        raw.undeclare()
        detector.close()
    """
)


def test_detector_to_driver_across_processes() -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    child = subprocess.Popen(
        [sys.executable, "-c", CHILD, endpoint],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        assert child.stdout is not None and child.stdin is not None
        assert child.stdout.readline().strip() == "ready"
        url = f"zenoh:fleet/husky1/detections?connect={endpoint}"
        received, arrivals = [], []
        with DetectionBus(url, clock=lambda: 42.0, wall=time.perf_counter) as bus:
            # wait for the route: the child publishes only after "go", the peers are
            # connected once the driver's session has opened (connect endpoint given)
            assert bus.recv(timeout=0.5) is None
            child.stdin.write("go\n")
            child.stdin.flush()
            sent_line = child.stdout.readline().split()
            assert sent_line[0] == "sent"
            sent = int(sent_line[1])
            while (det := bus.recv(timeout=2.0)) is not None:
                received.append(det)
                arrivals.append((bus.last_arrival, time.perf_counter(), time.time()))
                if len(received) == sent and sum(bus.rejected.values()) == 16:
                    break
            health = bus.health()
        child.stdin.write("done\n")
        child.stdin.flush()
        assert child.wait(timeout=10) == 0
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
    assert sent == 40  # t1 in range at every step, t2 never (50 m away)
    assert len(received) == sent
    assert {d.target_id for d in received} == {"t1"}
    z = np.array([d.relative_position for d in received])
    # eq. 9: robot (2, 1) minus target (0, 0) plus N(0, diag(1e-4, 4e-4))
    assert np.abs(z.mean(axis=0) - [2.0, 1.0]).max() < 0.02
    assert np.all(np.abs(z - [2.0, 1.0]) < 5 * np.sqrt([1e-4, 4e-4]))
    stamps = [d.stamp for d in received]
    assert stamps == sorted(stamps) and stamps[0] == 0.0
    np.testing.assert_allclose(received[0].covariance, np.diag([1e-4, 4e-4]))
    assert health["delivered"] == sent
    assert health["rejected"] == {
        "malformed": 4, "unknown_version": 4, "not_finite": 4, "not_positive_definite": 4,
    }  # fmt: skip
    assert health["received"] == sent + 16 and health["last_delivery"] == 42.0
    # each sample carries the publisher's Zenoh timestamp (zenoh_config turns it on):
    # published before it was returned, and shortly before on one host; the callback's
    # wall time came before recv() returned it
    for arrival, returned, real in arrivals:
        assert arrival is not None and arrival.wall <= returned
        assert 0.0 <= real - arrival.published < 2.0
