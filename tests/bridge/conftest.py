"""Shared fixture: one real roscore for the ROS 1 tests of this directory."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from ros1_master import roscore


@pytest.fixture(scope="session")
def ros1_env(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, str]]:
    """Environment (ROS_MASTER_URI, ROS_IP, ROS_HOME, PYTHONPATH) of a running roscore."""
    with roscore(tmp_path_factory.mktemp("ros_home")) as env:
        yield env
