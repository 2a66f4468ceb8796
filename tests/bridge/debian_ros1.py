"""Debian's ROS 1 for the independent test processes (the LIO-SAM double, the ROS 1 probe).

Written apart from ``bridge.ros1.ros1_path`` on purpose, so those processes share no code
with the bridge they check: dist-packages is appended, and the message packages the
venv's ROS 2 wheels shadow are loaded from Debian explicitly.
"""

import importlib.machinery
import importlib.util
import sys

DIST = "/usr/lib/python3/dist-packages"


def use_debian_ros1(message_packages: tuple[str, ...]) -> None:
    """Append Debian's dist-packages; load ``message_packages`` from there."""
    sys.path.append(DIST)
    for name in message_packages:
        spec = importlib.machinery.PathFinder.find_spec(name, [DIST])
        if spec is None or spec.loader is None:
            raise ImportError(f"{name} not in {DIST}: install Debian's ROS 1 packages")
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
