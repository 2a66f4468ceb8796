"""``drivers.can_capture.summarize`` on hand-written candump ``-L`` logs."""

from __future__ import annotations

import struct
from pathlib import Path

import pytest

from drivers.can_capture import CaptureError, summarize

JOINTS = ((101, 1), (102, 1), (103, -1), (104, -1))


def feedback_line(t: float, can_id: int, index: int, value: float) -> str:
    arb = (0x7000 << 7) | can_id
    return f"({t:.6f}) can0 {arb:08X}#{struct.pack('<Bf', index, value).hex().upper()}"


def write_log(tmp_path: Path, lines: list[str]) -> Path:
    path = tmp_path / "husky.log"
    path.write_text("\n".join(lines) + "\n")
    return path


def driving_log(cycles: int, speed: float = 2.0) -> list[str]:
    """Every joint drives its wheel forward at ``speed`` rad/s, 50 Hz feedback."""
    lines = []
    for k in range(cycles):
        t = 1000.0 + 0.02 * k
        for can_id, direction in JOINTS:
            lines.append(feedback_line(t, can_id, 2, speed * direction))
            lines.append(feedback_line(t, can_id, 3, speed * direction * 0.02 * k))
    return lines


def test_summary_counts_decoded_and_rejected(tmp_path: Path) -> None:
    lines = driving_log(50)
    lines[10:10] = [
        "(1000.020000) can0 00380065#030000",  # wrong DLC
        "(1000.020000) can0 00380066#0900002842",  # index 9
        "(1000.020000) can0 001ABCDE#0000000000",  # unknown id
        "(1000.020000) can0 065#0300002842",  # standard (11-bit) id
        "(1000.020000) can0 200000A0#0000000000000000",  # error frame, bus error + no-ACK
        "(1000.020000) can0 003800E5#0000020401",  # status: version u32 0x01040200
    ]
    summary = summarize(write_log(tmp_path, lines))
    assert summary.kind == "can"
    assert summary.counts["FEEDBACK"] == 400
    assert summary.counts["STATUS"] == 1
    assert summary.counts["ERROR"] == 1
    assert summary.counts["REJECTED"] == 4
    assert summary.rejected == {"wrong_dlc": 1, "index_out_of_range": 1, "unknown_id": 1,
                                "standard_id": 1, "error_frame": 1}
    assert summary.decoded["WheelOdometry"] == 50  # one per complete feedback cycle
    assert summary.details["travel_m"]["left"] == pytest.approx(2.0 * 0.98 * 0.1625, rel=1e-5)
    assert summary.details["joints"]["rear_left"]["version"] == "1.4.2"
    assert summary.t_start == pytest.approx(1000.0)
    assert summary.t_end == pytest.approx(1000.98)
    assert summary.rates()["FEEDBACK"] == pytest.approx(400 / 0.98)


def test_summary_reports_a_power_reset_and_a_silent_controller(tmp_path: Path) -> None:
    lines = driving_log(30)
    # joint 104 resets at cycle 15: its travel restarts from 0
    reset = [ln if not ln.split()[2].startswith("00380068#03") or i < 15 * 8
             else feedback_line(1000.0 + 0.02 * (i // 8), 104, 3, -2.0 * 0.02 * (i // 8 - 15))
             for i, ln in enumerate(lines)]
    # then controller 103 goes quiet for the last 10 cycles
    quiet = [ln for i, ln in enumerate(reset) if not (i >= 20 * 8 and "00380067#" in ln)]
    summary = summarize(write_log(tmp_path, quiet))
    assert summary.details["health_events"]["power_reset"] == 1
    assert summary.details["health_events"]["silent"] == 1
    assert summary.details["joints"]["rear_right"]["power_resets"] == 1
    assert summary.details["joints"]["front_right"]["silent_at_end"]
    # odometry stops when 103 goes quiet, and never jumps back at the reset
    assert summary.details["travel_m"]["right"] == pytest.approx(
        2.0 * 0.02 * 19 * 0.1625, abs=2.0 * 0.02 * 0.1625)


def test_candump_text_under_another_suffix(tmp_path: Path) -> None:
    path = tmp_path / "husky_candump.txt"
    path.write_text("\n".join(driving_log(5)) + "\n")
    assert summarize(path).decoded["WheelOdometry"] == 5


def test_bad_files_raise_a_typed_error(tmp_path: Path) -> None:
    with pytest.raises(CaptureError, match="no such"):
        summarize(tmp_path / "missing.log")
    garbage = tmp_path / "garbage.log"
    garbage.write_text("this is not a candump line\n")
    with pytest.raises(CaptureError, match="malformed"):
        summarize(garbage)
    unknown = tmp_path / "capture.xyz"
    unknown.write_text("")
    with pytest.raises(CaptureError):
        summarize(unknown)
