"""With a signing key, an autopilot that sends unsigned MAVLink is diagnosed, never used (issue 21 item 4).

The diagnosis (``companion.vehicle.signing_check``) reads only the unsigned HEARTBEAT and AUTOPILOT_VERSION,
and turns them into ``UnsignedAutopilotError`` naming the stack, the release and what to do. The link test at
the end runs a real UDP socket as a vehicle that answers nothing (so its version stays unknown).
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import socket
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from companion.vehicle import GeodeticOrigin, LinkConfig, VehicleLink
from companion.vehicle.errors import UnsignedAutopilotError, VehicleLinkError
from companion.vehicle.signing_check import UnsignedAutopilotWatch, firmware_version_text

PX4, ARDUPILOT, INVALID = 12, 3, 8
QUAD, GCS = 2, 6


def _hb(autopilot: int = PX4, system: int = 1, component: int = 1, mav_type: int = QUAD) -> Any:
    enc = mavlink2.MAVLink(None, system, component)
    msg = enc.heartbeat_encode(mav_type, autopilot, 0, 0, 3)
    return enc.decode(bytearray(msg.pack(enc)))


def _version(sw: int, system: int = 1, component: int = 1) -> Any:
    enc = mavlink2.MAVLink(None, system, component)
    msg = enc.autopilot_version_encode(0xECFF, sw, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 0)
    return enc.decode(bytearray(msg.pack(enc)))


@pytest.mark.parametrize(("sw", "text"), [(0x010F00FF, "1.15.0"), (0x011002FF, "1.16.2"), (0x040507FF, "4.5.7"),
                                          (0x01110040, "1.17.0 alpha"), (0x010E03C0, "1.14.3 rc")])
def test_flight_sw_version_as_a_release(sw: int, text: str) -> None:
    assert firmware_version_text(sw) == text


def test_px4_before_1_17_is_named_with_its_version_and_the_way_out() -> None:
    w = UnsignedAutopilotWatch(autopilot_component=1)
    assert w.feed(_hb(PX4, system=1), ("127.0.0.1", 24540), now=10.0)
    assert w.system == 1 and w.address == ("127.0.0.1", 24540)
    assert w.verdict(now=10.5) is None  # a signed HEARTBEAT may still come: not yet
    assert w.feed(_version(0x010F00FF), None, now=10.6)
    err = w.verdict(now=11.6)
    assert isinstance(err, UnsignedAutopilotError) and isinstance(err, VehicleLinkError)
    assert (err.autopilot, err.version, err.system) == ("PX4", "1.15.0", 1)
    text = str(err)
    assert text.startswith("signing is configured but the autopilot (PX4 1.15.0, sysid 1) sends unsigned MAVLink")
    assert "before v1.17" in text and "no MAVLink signing" in text and "vehicle.signing_key" in text


def test_a_px4_that_can_sign_is_told_to_provision_the_key() -> None:
    w = UnsignedAutopilotWatch()
    w.feed(_hb(PX4, system=4), None, now=0.0)
    w.feed(_version(0x011200FF, system=4), None, now=0.1)
    err = w.verdict(now=5.0)
    assert err is not None and err.version == "1.18.0" and err.system == 4
    assert "(PX4 1.18.0, sysid 4)" in str(err) and "provision" in str(err) and "before v1.17" not in str(err)


def test_ardupilot_is_told_about_setup_signing() -> None:
    w = UnsignedAutopilotWatch()
    w.feed(_hb(ARDUPILOT), None, now=0.0)
    w.feed(_version(0x040507FF), None, now=0.2)
    err = w.verdict(now=2.0)
    assert err is not None and (err.autopilot, err.version) == ("ArduPilot", "4.5.7")
    assert "(ArduPilot 4.5.7, sysid 1)" in str(err) and "SETUP_SIGNING" in str(err)
    assert "SERIALn_PROTOCOL" in str(err)


def test_no_version_still_names_the_stack_once_the_wait_is_over() -> None:
    w = UnsignedAutopilotWatch(window_s=3.0)
    w.feed(_hb(PX4), None, now=0.0)
    assert w.next_request(now=0.0)  # ask for AUTOPILOT_VERSION at once ...
    assert not w.next_request(now=0.2)  # ... then not more often than every 0.5 s
    assert w.next_request(now=0.6)
    assert w.verdict(now=2.9) is None  # no AUTOPILOT_VERSION yet: keep asking until the window ends
    err = w.verdict(now=3.0)
    assert err is not None and err.autopilot == "PX4" and err.version is None
    assert "(PX4, version unknown: no AUTOPILOT_VERSION came, sysid 1)" in str(err)


def test_only_the_autopilot_is_diagnosed() -> None:
    w = UnsignedAutopilotWatch(autopilot_component=1, target_system=2)
    assert not w.feed(_hb(PX4, system=1), None, now=0.0)  # not our system
    assert not w.feed(_hb(PX4, system=2, component=100), None, now=0.0)  # the camera
    assert not w.feed(_hb(INVALID, system=2, mav_type=GCS), None, now=0.0)  # a ground station
    assert not w.feed(_version(0x010F00FF, system=2), None, now=0.0)  # a version with no heartbeat first
    assert w.verdict(now=100.0) is None and not w.next_request(now=100.0)
    assert w.feed(_hb(PX4, system=2), None, now=1.0)
    assert not w.feed(_version(0x010F00FF, system=2, component=100), None, now=1.1)  # not the autopilot's
    assert w.verdict(now=100.0) is not None


def test_an_unsupported_autopilot_is_named_by_its_number() -> None:
    w = UnsignedAutopilotWatch()
    w.feed(_hb(autopilot=4), None, now=0.0)  # MAV_AUTOPILOT_OPENPILOT
    err = w.verdict(now=10.0)
    assert err is not None and err.autopilot == "MAV_AUTOPILOT 4" and "not supported" in str(err)


# ---- the link, against a socket that sends unsigned PX4 heartbeats and answers nothing ----------------------
@pytest.fixture
def key_path(tmp_path: Path) -> Path:
    p = tmp_path / "mav.key"
    p.write_text(bytes(range(1, 33)).hex() + "\n")
    os.chmod(p, 0o600)
    return p


@pytest.fixture
def unsigned_px4() -> Iterator[tuple[int, list[bytes]]]:
    """(the companion's port, what reached the vehicle): a PX4-like vehicle sending unsigned HEARTBEATs at 5 Hz
    to that port, answering nothing (no AUTOPILOT_VERSION)."""
    from companion.sim.procs import free_udp_block

    port = free_udp_block(1)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(0.05)
    enc = mavlink2.MAVLink(None, 1, 1)
    got: list[bytes] = []
    stop = threading.Event()

    def run() -> None:
        deadline = time.monotonic() + 60.0
        while not stop.is_set() and time.monotonic() < deadline:
            sock.sendto(enc.heartbeat_encode(QUAD, PX4, 0, 0, 3).pack(enc), ("127.0.0.1", port))
            t_next = time.monotonic() + 0.2
            while time.monotonic() < t_next:
                with contextlib.suppress(OSError):  # a timeout: nothing came
                    got.append(sock.recv(4096))

    t = threading.Thread(target=run, daemon=True)
    t.start()
    try:
        yield port, got
    finally:
        stop.set()
        t.join(2.0)
        sock.close()


def test_the_link_refuses_at_start_up_and_never_uses_the_unsigned_frames(
        unsigned_px4: tuple[int, list[bytes]], key_path: Path) -> None:
    port, reached = unsigned_px4
    link = VehicleLink(LinkConfig(f"udpin://127.0.0.1:{port}", GeodeticOrigin(47.397742, 8.545594, 488.0),
                                  signing_key_path=str(key_path)))
    t0 = time.monotonic()
    with pytest.raises(UnsignedAutopilotError) as err:
        link.open(timeout_s=20.0)
    assert time.monotonic() - t0 < 6.0  # the diagnosis, not the 20 s wait for a heartbeat
    assert err.value.autopilot == "PX4" and err.value.version is None and err.value.system == 1
    # nothing of it reached the state: no autopilot, no heartbeat, no message counted
    assert link.autopilot is None and link.target_system is None
    fresh = VehicleLink(link.config).state()
    assert dataclasses.replace(link.state(), time_s=0.0) == dataclasses.replace(fresh, time_s=0.0)
    assert link.health().heartbeat_age_s is None and link.health().messages_received == 0
    # what the vehicle got: only signed AUTOPILOT_VERSION requests (MAV_CMD_REQUEST_MESSAGE 148)
    decoder = mavlink2.MAVLink(None)
    decoder.signing.secret_key = bytes(range(1, 33))  # the key in key_path
    msgs = [decoder.decode(bytearray(b)) for b in reached]
    assert msgs and all(m.get_signed() for m in msgs)
    assert {(m.get_type(), getattr(m, "command", None), getattr(m, "param1", None)) for m in msgs} == {
        ("COMMAND_LONG", 512, 148.0)}
