"""One robot's inner loop over a testbed stream (paper §III steps 2-8, Fig. 2).

SLAM measurements go to the engine (step 2); each detection goes to the tracking
module, which pulls the SLAM pose marginal through the CF (steps 3-5), and then
sends its pose information back (steps 7-8). The loop has no math of its own.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import Any

from estimation.slam.base import SlamEngine
from estimation.tracking import TrackingModule
from estimation.types import TargetDetection


def run_inner_loop(
    stream: Iterable[Any],
    slam: SlamEngine,
    tracking: TrackingModule,
    *,
    keep: Callable[[Any], bool] = lambda _m: True,
    send_back: bool = True,
) -> list[Any]:
    """Feed ``stream`` (measurements for which ``keep`` is true); return what was fed."""
    fed: list[Any] = []
    for m in stream:
        if not keep(m):
            continue
        if isinstance(m, TargetDetection):
            tracking.on_detection(m)
            if send_back:
                tracking.send_pose_information()
        else:
            slam.ingest(m)
        fed.append(m)
    return fed
