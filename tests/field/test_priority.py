"""The estimator thread's scheduling priority (field/priority.py, ``runtime`` config)."""

from __future__ import annotations

import os
import subprocess
import sys
import threading
from collections.abc import Callable

import pytest

from field.config import RuntimeConfig
from field.priority import PriorityError, favour_this_thread


def _in_thread(action: Callable[[], object]) -> object:
    """``action()``'s result (or the exception it raised) in a fresh thread."""
    out: list[object] = []

    def run() -> None:
        try:
            out.append(action())
        except Exception as exc:  # handed to the test, which asserts on it
            out.append(exc)

    thread = threading.Thread(target=run)
    thread.start()
    thread.join(10)
    return out[0]


def test_niceness_applies_to_the_calling_thread_only() -> None:
    before = os.getpriority(os.PRIO_PROCESS, threading.get_native_id())

    def favour() -> int:
        favour_this_thread(RuntimeConfig(estimator_nice=min(before + 3, 19)))
        return os.getpriority(os.PRIO_PROCESS, threading.get_native_id())

    assert _in_thread(favour) == min(before + 3, 19)
    assert os.getpriority(os.PRIO_PROCESS, threading.get_native_id()) == before


def test_realtime_priority_is_set_or_refused_with_the_fix() -> None:
    def favour() -> tuple[int, int]:
        favour_this_thread(RuntimeConfig(estimator_realtime=10))
        return os.sched_getscheduler(0), os.sched_getparam(0).sched_priority

    result = _in_thread(favour)
    if isinstance(result, PriorityError):  # no CAP_SYS_NICE here
        assert "CAP_SYS_NICE" in str(result) and "runtime.estimator_realtime" in str(result)
    else:
        assert result == (os.SCHED_FIFO, 10)
    assert os.sched_getscheduler(0) == os.SCHED_OTHER  # the test's own thread unchanged


def test_without_the_capability_a_negative_niceness_is_a_priority_error() -> None:
    # an unprivileged child (root drops to 'nobody' first), so the refusal is certain
    code = (
        "import os, sys\n"
        "from field.config import RuntimeConfig\n"
        "from field.priority import PriorityError, favour_this_thread\n"
        "if os.geteuid() == 0:\n"
        "    os.setgid(65534); os.setuid(65534)\n"
        "try:\n"
        "    favour_this_thread(RuntimeConfig(estimator_nice=-5))\n"
        "except PriorityError as exc:\n"
        "    print(exc); sys.exit(3)\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=60,
        cwd=os.path.dirname(os.path.dirname(os.path.dirname(__file__))),
    )  # fmt: skip
    assert done.returncode == 3, done.stderr
    assert "nice=-5" in done.stdout and "CAP_SYS_NICE" in done.stdout


@pytest.mark.parametrize(
    "values", [{"estimator_nice": -21}, {"estimator_realtime": 0}, {"gil_switch_interval_s": 0}]
)
def test_out_of_range_runtime_values_are_refused(values: dict[str, int]) -> None:
    with pytest.raises(ValueError):
        RuntimeConfig(**values)
