"""Lynx codec against hand-built golden frames (reference/hardware-protocols.md 2.1-2.3, 9.2)."""

import math

import pytest

from drivers import lynx
from drivers.lynx import FeedbackIndex, LynxDecodeError, MessageId, StatusIndex

# (msg_id, can_id, full id) from the table in section 2.2; the last two rows are derived.
GOLDEN_IDS = [
    (MessageId.VELOCITY_DEMAND, 101, 0x3035E5),
    (MessageId.FEEDBACK, 101, 0x380065),
    (MessageId.STATUS, 101, 0x3800E5),
    (MessageId.DEBUG, 101, 0x380165),
    (MessageId.VELOCITY_DEMAND, 104, 0x3035E8),
]


@pytest.mark.parametrize(("msg_id", "can_id", "full"), GOLDEN_IDS)
def test_identifier_matches_reference_table(msg_id: int, can_id: int, full: int) -> None:
    assert lynx.arbitration_id(msg_id, can_id) == full
    assert lynx.split_id(full) == (msg_id, can_id)


def test_can_id_must_fit_seven_bits() -> None:
    with pytest.raises(ValueError, match="7 bits"):
        lynx.arbitration_id(MessageId.FEEDBACK, 128)


def test_velocity_demand_golden_bytes() -> None:
    assert lynx.encode_velocity_demand(1.0) == bytes.fromhex("0000803f")
    assert lynx.encode_velocity_demand(-2.5) == bytes.fromhex("000020c0")
    msg = lynx.decode(0x3035E5, bytes.fromhex("000020c0"))
    assert msg == lynx.VelocityDemand(101, -2.5)


def test_velocity_demand_rejects_non_finite() -> None:
    with pytest.raises(ValueError, match="finite"):
        lynx.encode_velocity_demand(math.nan)


@pytest.mark.parametrize(
    ("payload", "index", "value"),
    [
        ("0000002040", FeedbackIndex.CURRENT, 2.5),
        ("010000c841", FeedbackIndex.VOLTAGE, 25.0),
        ("02000080bf", FeedbackIndex.VELOCITY, -1.0),
        ("0300002842", FeedbackIndex.TRAVEL, 42.0),
    ],
)
def test_feedback_golden_frames(payload: str, index: FeedbackIndex, value: float) -> None:
    data = bytes.fromhex(payload)
    assert lynx.encode_feedback(index, value) == data
    assert lynx.decode(0x380066, data) == lynx.Feedback(102, index, value)


def test_status_version_and_flags_are_uint32() -> None:
    version = bytes.fromhex("0001030201")  # index 0, u32 0x01020301: 1.2.3 debug build
    status = lynx.decode(0x3800E5, version)
    assert status == lynx.Status(101, StatusIndex.VERSION, 0x01020301)
    assert str(lynx.FirmwareVersion.from_u32(int(status.value))) == "1.2.3-debug"
    flags = lynx.decode(0x3800E7, bytes.fromhex("0600800000"))
    assert flags == lynx.Status(103, StatusIndex.ERROR_FLAGS, 0x8000)
    assert lynx.encode_status(StatusIndex.ERROR_FLAGS, 0x8000) == bytes.fromhex("0600800000")


def test_status_temperature_is_float() -> None:
    data = bytes.fromhex("0100000c42")  # motor temp 35.0 C
    assert lynx.encode_status(StatusIndex.MOTOR_TEMP, 35.0) == data
    assert lynx.decode(0x3800E8, data) == lynx.Status(104, StatusIndex.MOTOR_TEMP, 35.0)


@pytest.mark.parametrize(
    ("arb_id", "payload", "reason"),
    [
        (0x380065, "030000", "wrong_dlc"),  # the reference driver's index-255 path
        (0x380065, "0300002842ff", "wrong_dlc"),
        (0x3035E5, "0000803f00", "wrong_dlc"),
        (0x380065, "0900002842", "index_out_of_range"),
        (0x3800E5, "0700000000", "index_out_of_range"),
        (0x380165, "0000000000", "unknown_id"),  # DEBUG is not decoded
        (0x123456, "0000000000", "unknown_id"),
        (0x380065, "030000c07f", "non_finite"),  # NaN travel
    ],
)
def test_malformed_frames_raise_with_reason(arb_id: int, payload: str, reason: str) -> None:
    with pytest.raises(LynxDecodeError) as err:
        lynx.decode(arb_id, bytes.fromhex(payload))
    assert err.value.reason == reason


def test_frame_kind_and_controller_checks() -> None:
    data = bytes.fromhex("0300002842")
    with pytest.raises(LynxDecodeError, match="remote_frame"):
        lynx.decode(0x380065, data, is_remote_frame=True)
    with pytest.raises(LynxDecodeError, match="standard_id"):
        lynx.decode(0x065, data, is_extended_id=False)
    with pytest.raises(LynxDecodeError, match="unknown_id"):
        lynx.decode(0x380069, data, known_can_ids=frozenset({101, 102, 103, 104}))


def test_error_frame_classes() -> None:
    frame = lynx.decode_error_frame(lynx.CAN_ERR_FLAG | 0x40 | 0x20, bytes(8))
    assert frame.classes == {"bus_off", "no_ack"}
    assert frame.bus_off and not frame.restarted
    assert lynx.decode_error_frame(0x100, bytes(8)).restarted
