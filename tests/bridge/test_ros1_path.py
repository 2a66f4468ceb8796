"""``enable_ros1``: Debian's dist-packages appended, ROS 1 messages routed, clashes reported.

Each case runs in a fresh interpreter: module caches are per process.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def _run(code: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=60
    )


def test_ros1_messages_come_from_debian_and_venv_still_wins() -> None:
    done = _run(
        "import sys\n"
        "from bridge.ros1.ros1_path import DIST_PACKAGES, enable_ros1\n"
        "enable_ros1(); enable_ros1()\n"
        "import rospy, nav_msgs.msg, rosgraph_msgs.msg, yaml, numpy\n"
        "assert sys.path[-1] == DIST_PACKAGES and sys.path.count(DIST_PACKAGES) == 1\n"
        "assert nav_msgs.__file__.startswith(DIST_PACKAGES), nav_msgs.__file__\n"
        "assert hasattr(rosgraph_msgs.msg, 'Log')\n"
        "assert not numpy.__file__.startswith(DIST_PACKAGES)\n"
        "print(nav_msgs.msg.Odometry._md5sum)\n"
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "cd5e73d190d741a2f92e81eda573aca7"  # Noetic's md5 (§4)


def test_ros2_messages_already_loaded_is_a_clear_error() -> None:
    done = _run(
        "import nav_msgs.msg\n"
        "from bridge.ros1.ros1_path import Ros1UnavailableError, enable_ros1\n"
        "try:\n    enable_ros1()\nexcept Ros1UnavailableError as err:\n    print(err)\n"
    )
    assert done.returncode == 0, done.stderr
    assert "nav_msgs" in done.stdout and "own process" in done.stdout


def test_missing_rospy_is_a_clear_error(tmp_path: Path) -> None:
    done = _run(
        "from bridge.ros1.ros1_path import Ros1UnavailableError, enable_ros1\n"
        f"try:\n    enable_ros1({str(tmp_path)!r})\nexcept Ros1UnavailableError as err:\n"
        "    print(err)\n"
    )
    assert "system-deps.sh" in done.stdout, done.stderr
