"""Ground truth of an emulated run, written as JSON lines for the runtime's review.

One line every ``period_s`` of sim time: ``{"t": s, "robots": {id: [x, y, z, yaw]},
"targets": {id: [X, Xdot, Y, Ydot]}}``. JSON lines keep ``sim_hw`` free of the
runtime's log format: ``field sim`` converts them into the fleet log's truth topics.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import IO

from sim_hw.interfaces import WorldView


class TruthWriter:
    def __init__(self, path: str | Path, world: WorldView, period_s: float = 0.1) -> None:
        self._file: IO[str] = Path(path).open("w")  # noqa: SIM115 - open for the run; close()
        self._world = world
        self._period = period_s
        self._next = 0.0
        self.lines = 0

    def step(self, now: float) -> None:
        if now + 1e-9 < self._next:
            return
        robots = {}
        for robot_id in self._world.robot_ids():
            truth = self._world.robot_truth(robot_id)
            robots[robot_id] = [*map(float, truth.position), float(truth.yaw)]
        targets = {k: [float(v) for v in s] for k, s in self._world.target_states().items()}
        self._file.write(json.dumps({"t": now, "robots": robots, "targets": targets}) + "\n")
        self.lines += 1
        self._next = now + self._period

    def close(self) -> None:
        self._file.close()
