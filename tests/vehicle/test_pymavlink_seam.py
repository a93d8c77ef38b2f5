"""The parts of pymavlink the link uses beyond its documented calls, held here so that a pymavlink release
that changes them fails loudly (``pyproject.toml`` bounds pymavlink below 2.5 for the same reason).

Used by ``companion/vehicle/link.py`` and ``transport.py``: the codec's ``signing`` fields (set as
``mavfile.setup_signing`` sets them, and its rejection counters), ``robust_parsing`` turning a bad frame into
BAD_DATA, ``parse_buffer`` and the parser's state that ``receiver.reset_parser`` clears, and ``mavtcp`` / ``mavserial`` as byte pipes (``recv``, ``write``, ``port``)."""

from __future__ import annotations

import inspect
import socket
import time

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from companion.vehicle.receiver import reset_parser


def _codec(key: bytes | None) -> mavlink2.MAVLink:
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=191)
    mav.robust_parsing = True
    if key is not None:  # what VehicleLink._setup_signing does
        mav.signing.secret_key = key
        mav.signing.sign_outgoing = True
        mav.signing.allow_unsigned_callback = None
        mav.signing.link_id = 1
        mav.signing.timestamp = int((time.time() - 1420070400) * 100_000)
    return mav


def test_signing_fields_and_counters() -> None:
    key = bytes(range(32))
    sender, receiver = _codec(key), _codec(key)
    frame = bytes(sender.heartbeat_encode(18, 8, 0, 0, 4).pack(sender))
    assert frame[0] == 0xFD and frame[2] & 0x01  # MAVLink 2, signed
    msgs = receiver.parse_buffer(frame)
    assert msgs is not None and [m.get_type() for m in msgs] == ["HEARTBEAT"]
    unsigned = bytes(_codec(None).heartbeat_encode(18, 8, 0, 0, 4).pack(_codec(None)))
    rejected = receiver.parse_buffer(unsigned) or []
    assert [m.get_type() for m in rejected] == ["BAD_DATA"] and "signature" in rejected[0].reason
    assert receiver.signing.badsig_count == 0  # unsigned is not a bad signature (Receiver tells them apart)
    forged = bytes(_codec(bytes(32)).heartbeat_encode(18, 8, 0, 0, 4).pack(_codec(bytes(32))))
    rejected = receiver.parse_buffer(forged) or []
    assert [m.get_type() for m in rejected] == ["BAD_DATA"] and "signature" in rejected[0].reason
    assert receiver.signing.badsig_count == 1
    assert isinstance(receiver.signing.timestamp, int) and receiver.signing.link_id == 1


def test_robust_parsing_and_parse_buffer() -> None:
    mav = _codec(None)
    frame = bytes(mav.heartbeat_encode(18, 8, 0, 0, 4).pack(mav))
    broken = frame[:-1] + bytes([frame[-1] ^ 0xFF])  # bad CRC
    assert [m.get_type() for m in _codec(None).parse_buffer(broken) or []] == ["BAD_DATA"]
    assert [m.get_type() for m in _codec(None).parse_buffer(frame + frame) or []] == ["HEARTBEAT", "HEARTBEAT"]


def test_mavfile_byte_pipes() -> None:
    assert {"autoreconnect", "retries"} <= set(inspect.signature(mavutil.mavtcp).parameters)
    assert "baud" in inspect.signature(mavutil.mavserial).parameters
    with socket.socket() as server:
        server.bind(("127.0.0.1", 0))
        server.listen(1)
        port = server.getsockname()[1]
        tcp = mavutil.mavtcp(f"127.0.0.1:{port}", autoreconnect=True)
        try:
            peer, _ = server.accept()
            with peer:
                assert tcp.port.fileno() >= 0  # MavfileTransport waits on its port (fd is not kept on reconnect)
                tcp.write(b"out")
                assert peer.recv(10) == b"out"
                peer.sendall(b"in")
                deadline = time.monotonic() + 2.0
                data = b""
                while not data and time.monotonic() < deadline:
                    data = bytes(tcp.recv(4096) or b"")
                    time.sleep(0.01)
                assert data == b"in"
        finally:
            tcp.close()


def test_a_partial_frame_is_forgotten_by_reset_parser() -> None:
    mav = _codec(None)
    frame = bytes(mav.heartbeat_encode(18, 8, 0, 0, 4).pack(mav))
    parser = _codec(None)
    fresh = (bytearray(parser.buf), parser.buf_index, parser.expected_length, parser.have_prefix_error)
    assert parser.parse_buffer(frame[:7]) is None and parser.buf_len() == 7  # waits for the rest
    reset_parser(parser)
    assert (parser.buf, parser.buf_index, parser.expected_length, parser.have_prefix_error) == fresh
    assert parser.buf_len() == 0
    assert [m.get_type() for m in parser.parse_buffer(frame) or []] == ["HEARTBEAT"]
