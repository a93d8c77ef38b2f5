"""The vehicle link's pre-decode filter: a datagram's message id (and its sender and sequence number, for
the loss meter) is read only from exactly one frame."""

from __future__ import annotations

from typing import Any

import pytest

from companion.vehicle.receiver import single_frame


def _frame_id(data: bytes) -> int | None:
    frame = single_frame(data)
    return None if frame is None else frame[0]


@pytest.fixture(scope="module")
def mavlink2() -> Any:
    from pymavlink.dialects.v20 import ardupilotmega as m

    return m


def _pack(m: Any, msg: Any, signed: bool = False, seq: int = 0) -> bytes:
    mav = m.MAVLink(None, srcSystem=7, srcComponent=190)
    mav.seq = seq
    if signed:
        mav.signing.secret_key = bytes(32)
        mav.signing.link_id = 1
        mav.signing.timestamp = 1
        mav.signing.sign_outgoing = True
    return bytes(msg.pack(mav))


def test_ids_of_single_frames(mavlink2: Any) -> None:
    m = mavlink2
    local = m.MAVLink_local_position_ned_message(1, 0, 0, 0, 0, 0, 0)
    gimbal = m.MAVLink_gimbal_device_attitude_status_message(1, 1, 0, 0, (1, 0, 0, 0), 0, 0, 0, 0)
    assert _frame_id(_pack(m, local)) == m.MAVLINK_MSG_ID_LOCAL_POSITION_NED
    assert _frame_id(_pack(m, local, signed=True)) == m.MAVLINK_MSG_ID_LOCAL_POSITION_NED
    assert _frame_id(_pack(m, gimbal)) == m.MAVLINK_MSG_ID_GIMBAL_DEVICE_ATTITUDE_STATUS  # a 3-byte id (285)
    assert single_frame(_pack(m, local, seq=201)) == (m.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 7, 190, 201)
    assert single_frame(_pack(m, local, signed=True, seq=5)) == (m.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 7, 190, 5)


def test_anything_but_one_whole_frame_goes_to_the_parser(mavlink2: Any) -> None:
    m = mavlink2
    frame = _pack(m, m.MAVLink_local_position_ned_message(1, 0, 0, 0, 0, 0, 0))
    assert _frame_id(frame + frame) is None  # two frames in one datagram
    assert _frame_id(frame[:-1]) is None  # truncated
    assert _frame_id(b"") is None
    assert _frame_id(b"\x00" * len(frame)) is None  # no start byte


def test_mavlink1_frame() -> None:
    # STX 0xFE, len 0, seq, sys, comp, msgid 0 (HEARTBEAT has a payload; an id is all that is read), 2 CRC
    assert single_frame(bytes([0xFE, 0, 9, 3, 1, 42, 0, 0])) == (42, 3, 1, 9)
