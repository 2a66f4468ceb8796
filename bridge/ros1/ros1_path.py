"""Make Debian's ROS 1 Python packages importable from the venv (ros-zenoh-integration.md §4).

Debian 12 installs rospy, genpy and the ROS 1 message packages into
``/usr/lib/python3/dist-packages``. That directory also holds pip, setuptools,
cryptography and more, so it is *appended* to ``sys.path`` (venv packages win),
never inserted first.

Appending alone is not enough here: the ROS 2 Jazzy wheels (the ``ros2`` extra) put
``std_msgs``, ``geometry_msgs``, ``nav_msgs``, ``sensor_msgs``, ``rosgraph_msgs``,
``visualization_msgs`` and ``diagnostic_msgs`` into the venv under the *same* top-level
names, and rospy then fails with ``cannot import name 'Log' from 'rosgraph_msgs.msg'``.
``enable_ros1`` therefore also installs a meta-path finder that resolves ROS message
packages (top-level names ending in ``_msgs`` or ``_srvs``) from dist-packages only.
One process can therefore use ROS 1 *or* ROS 2 messages, not both: run the ROS 1 and
ROS 2 bridges in separate processes. A process that already imported a ROS 2 message
package gets a ``Ros1UnavailableError`` naming it.
"""

from __future__ import annotations

import importlib.abc
import importlib.machinery
import sys
from collections.abc import Sequence
from pathlib import Path
from types import ModuleType

DIST_PACKAGES = "/usr/lib/python3/dist-packages"

_MESSAGE_SUFFIXES = ("_msgs", "_srvs")


class Ros1UnavailableError(ImportError):
    """ROS 1 cannot be imported in this process; the message says why and how to fix it."""


def _is_message_package(name: str) -> bool:
    return name.endswith(_MESSAGE_SUFFIXES)


class _Ros1MessageFinder(importlib.abc.MetaPathFinder):
    """Resolve top-level ROS message packages from Debian's dist-packages only."""

    def __init__(self, directory: str) -> None:
        self.directory = directory

    def find_spec(
        self, fullname: str, path: Sequence[str] | None, target: ModuleType | None = None
    ) -> importlib.machinery.ModuleSpec | None:
        if "." in fullname or not _is_message_package(fullname):
            return None
        return importlib.machinery.PathFinder.find_spec(fullname, [self.directory])


def _foreign_message_modules(directory: str) -> list[str]:
    """Already imported message packages that do not come from ``directory``."""
    foreign = []
    for name, module in list(sys.modules.items()):
        if "." in name or not _is_message_package(name):
            continue
        origin = getattr(module, "__file__", None) or ""
        if origin and not Path(origin).resolve().is_relative_to(Path(directory).resolve()):
            foreign.append(name)
    return sorted(foreign)


def enable_ros1(directory: str = DIST_PACKAGES) -> None:
    """Append Debian's dist-packages and route ROS message packages to it (idempotent).

    Raises ``Ros1UnavailableError`` when rospy is not installed (install the Debian
    packages with ``scripts/system-deps.sh``) or when ROS 2 message packages are
    already loaded in this process.
    """
    if not Path(directory, "rospy").is_dir():
        raise Ros1UnavailableError(
            f"rospy not found in {directory}; install the Debian ROS 1 packages "
            "(bash scripts/system-deps.sh, ros-zenoh-integration.md section 4)"
        )
    foreign = _foreign_message_modules(directory)
    if foreign:
        raise Ros1UnavailableError(
            f"ROS 2 message packages {foreign} are already imported in this process; "
            "ROS 1 and ROS 2 messages share names, so run the ROS 1 bridge in its own process"
        )
    if directory not in sys.path:
        sys.path.append(directory)
    if not any(
        isinstance(f, _Ros1MessageFinder) and f.directory == directory for f in sys.meta_path
    ):
        sys.meta_path.insert(0, _Ros1MessageFinder(directory))
