"""The estimator thread's scheduling priority (field/priority.py, ``runtime`` config)."""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import threading
from collections.abc import Callable
from pathlib import Path

import pytest
import yaml

from field.config import RuntimeConfig
from field.priority import PriorityError, check_priority, favour_this_thread

ROOT = Path(__file__).resolve().parents[2]
CAP_SYS_NICE = 23


def _has_cap_sys_nice() -> bool:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("CapEff:"):
            return bool(int(line.split()[1], 16) >> CAP_SYS_NICE & 1)
    return False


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
    if before > 16:
        pytest.skip(f"the test process already runs at niceness {before}")

    def favour() -> int:
        favour_this_thread(RuntimeConfig(estimator_nice=before + 3))
        return os.getpriority(os.PRIO_PROCESS, threading.get_native_id())

    assert _in_thread(favour) == before + 3
    assert os.getpriority(os.PRIO_PROCESS, threading.get_native_id()) == before


def test_realtime_priority_is_set_where_the_capability_allows_it() -> None:
    before = os.sched_getscheduler(0)

    def favour() -> tuple[int, int]:
        favour_this_thread(RuntimeConfig(estimator_realtime=10))
        policy = os.sched_getscheduler(0) & ~os.SCHED_RESET_ON_FORK
        return policy, os.sched_getparam(0).sched_priority

    result = _in_thread(favour)
    if _has_cap_sys_nice():
        assert result == (os.SCHED_FIFO, 10)
    else:
        assert isinstance(result, PriorityError)
        assert "CAP_SYS_NICE" in str(result) and "runtime.estimator_realtime" in str(result)
    assert os.sched_getscheduler(0) == before  # the test's own thread is unchanged


@pytest.mark.parametrize(
    ("setting", "refused"),
    [
        ("estimator_nice=-5", "niceness to -5"),
        ("zenoh_realtime=11", "Zenoh's threads SCHED_FIFO priority 11"),
    ],
)
def test_an_unprivileged_process_gets_a_priority_error_naming_the_fix(
    setting: str, refused: str
) -> None:
    # a child without the capability or a niceness limit (root drops to 'nobody')
    code = (
        "import os, resource, sys\n"
        "from field.config import RuntimeConfig\n"
        "from field.priority import PriorityError, check_priority\n"
        "resource.setrlimit(resource.RLIMIT_NICE, (0, 0))\n"
        "if os.geteuid() == 0:\n"
        "    try:\n"
        "        os.setgid(65534); os.setuid(65534)\n"
        "    except OSError:\n"
        "        sys.exit(4)\n"
        "try:\n"
        f"    check_priority(RuntimeConfig({setting}))\n"
        "except PriorityError as exc:\n"
        "    print(exc); sys.exit(3)\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=60, cwd=ROOT
    )
    if done.returncode == 4:
        pytest.skip("cannot drop to an unprivileged user here")
    assert done.returncode == 3, done.stderr
    assert refused in done.stdout and "CAP_SYS_NICE" in done.stdout
    assert f"runtime.{setting.split('=')[0]}" in done.stdout


def test_zenoh_threads_get_realtime_priority_as_they_appear() -> None:
    """The receive threads start with the first connection: a later ``update`` gives
    them the priority too (where the capability allows it; else a PriorityError)."""
    import zenoh

    from drivers.zenoh_config import zenoh_config
    from field.priority import ThreadFavour, zenoh_threads
    from sim_hw.runner import free_port

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    favour = ThreadFavour(RuntimeConfig(zenoh_realtime=11))
    assert ThreadFavour(RuntimeConfig()).update() == {}  # not asked: nothing touched
    with zenoh.open(zenoh_config(listen=[endpoint])) as listener:
        if not _has_cap_sys_nice():
            with pytest.raises(PriorityError, match=r"runtime\.zenoh_realtime"):
                favour.update()
            return
        try:
            first = favour.update()
            assert threading.get_native_id() not in first  # Python's threads are not Zenoh's
            with zenoh.open(zenoh_config(connect=[endpoint])) as peer:
                pub = peer.declare_publisher("test/favour")
                got = threading.Event()
                sub = listener.declare_subscriber("test/favour", lambda _: got.set())
                for _ in range(200):  # up to 10 s for the connection
                    pub.put(b"x")
                    if got.wait(0.05):
                        break
                assert got.is_set(), "the two sessions never connected"
                later = favour.update()
                assert any(name.startswith("rx-") for name in zenoh_threads().values())
                assert favour.favoured == zenoh_threads() == {**first, **later}
                assert favour.update() == {}  # each thread once
                for tid in favour.favoured:
                    assert os.sched_getscheduler(tid) & ~os.SCHED_RESET_ON_FORK == os.SCHED_FIFO
                    assert os.sched_getparam(tid).sched_priority == 11
                sub.undeclare()
                pub.undeclare()
        finally:  # the runtime outlives the sessions: back to normal for the other tests
            for tid in zenoh_threads():
                os.sched_setscheduler(tid, os.SCHED_OTHER, os.sched_param(0))


NODE_THREADS = """
import json, os, threading
from field.config import RuntimeConfig
from field.priority import PriorityError, ThreadFavour, favour_this_thread

runtime = RuntimeConfig(estimator_realtime=10, node_realtime=5)
ready, done = threading.Event(), threading.Event()
def estimator():
    try:
        favour_this_thread(runtime)
    except PriorityError as exc:  # no CAP_SYS_NICE: say so and stop
        print(json.dumps({"error": str(exc)}), flush=True)
        os._exit(0)
    ready.set()
    done.wait()
def reader():
    done.wait()
threads = [threading.Thread(target=estimator), threading.Thread(target=reader)]
for t in threads:
    t.start()
ready.wait()
try:
    favoured = ThreadFavour(runtime).update()
except PriorityError as exc:
    print(json.dumps({"error": str(exc)}))
else:
    policy = lambda t: [os.sched_getscheduler(t.native_id) & ~os.SCHED_RESET_ON_FORK,
                        os.sched_getparam(t.native_id).sched_priority]
    print(json.dumps({"estimator": policy(threads[0]), "reader": policy(threads[1]),
                      "main": [os.sched_getscheduler(0) & ~os.SCHED_RESET_ON_FORK,
                               os.sched_getparam(0).sched_priority],
                      "favoured": sorted(favoured) == sorted(
                          [t.native_id for t in threads[1:]] + [threading.get_native_id()])}))
done.set()
"""


def test_node_realtime_gives_every_other_thread_sched_fifo_below_the_estimator() -> None:
    """In a child process (pytest's own threads stay as they are): the reader and main
    threads get ``node_realtime``, the estimator keeps its higher priority."""
    import json

    out = subprocess.run([sys.executable, "-c", NODE_THREADS], cwd=ROOT, capture_output=True,
                         text=True, timeout=60, check=True).stdout  # fmt: skip
    result = json.loads(out)
    if not _has_cap_sys_nice():
        assert "runtime.node_realtime" in result["error"] or "runtime.estimator" in result["error"]
        return
    assert result["estimator"] == [os.SCHED_FIFO, 10]
    assert result["reader"] == [os.SCHED_FIFO, 5] and result["main"] == [os.SCHED_FIFO, 5]
    assert result["favoured"]


@pytest.mark.parametrize(
    "runtime",
    [{"node_realtime": 5}, {"node_realtime": 10, "estimator_realtime": 10}],
)
def test_node_realtime_needs_a_higher_estimator_priority(runtime: dict[str, int]) -> None:
    with pytest.raises(ValueError, match="node_realtime must be below estimator_realtime"):
        RuntimeConfig(**runtime)


def test_field_run_refuses_before_opening_anything(monkeypatch, tmp_path, capsys) -> None:
    import field.commands.run as command
    import field.run

    def refuse(runtime: RuntimeConfig) -> None:
        raise PriorityError("cannot give the estimator thread SCHED_FIFO priority 10")

    def no_session(*args: object, **kwargs: object) -> None:
        raise AssertionError("a Zenoh session was opened before the priority check")

    monkeypatch.setattr(field.run, "check_priority", refuse)
    monkeypatch.setattr(field.run.zenoh, "open", no_session)
    config = yaml.safe_load((ROOT / "launch_configs" / "husky1.yaml").read_text())
    config["runtime"] = {"estimator_realtime": 10}
    path = tmp_path / "robot.yaml"
    path.write_text(yaml.safe_dump(config))
    status = command.run(argparse.Namespace(config=str(path), run_dir=str(tmp_path / "run")))
    assert status == 2
    assert "SCHED_FIFO priority 10" in capsys.readouterr().err
    assert not (tmp_path / "run").exists()


def test_no_setting_checks_nothing(monkeypatch) -> None:
    import field.priority

    def refuse(runtime: RuntimeConfig) -> None:
        raise PriorityError("tried")

    monkeypatch.setattr(field.priority, "favour_this_thread", refuse)
    check_priority(RuntimeConfig())  # nothing to try: no thread, no error
    with pytest.raises(PriorityError):  # and a setting is tried
        check_priority(RuntimeConfig(estimator_nice=0))


@pytest.mark.parametrize(
    "values",
    [
        {"estimator_nice": -21},
        {"estimator_realtime": 0},
        {"estimator_realtime": True},  # not a priority: StrictInt
        {"zenoh_realtime": 100},
        {"estimator_nice": 5, "estimator_realtime": 10},  # nice means nothing under FIFO
        {"gil_switch_interval_s": 0},
    ],
)
def test_bad_runtime_values_are_refused(values: dict[str, object]) -> None:
    with pytest.raises(ValueError):
        RuntimeConfig(**values)

