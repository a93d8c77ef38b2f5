"""MAVLink signing against the vehicle model's releases (issue 21 item 4): PX4 v1.14-v1.16 have no signing,
ArduPilot signs only once a key was set up on it. With a key, the link fails at start-up naming the stack
and the release, within a few seconds, and never falls back to unsigned traffic."""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from companion.vehicle.errors import UnsignedAutopilotError
from sitl_mock.control import ControlClient
from tests.harness import open_link, start_vehicle_model

pytestmark = pytest.mark.timeout(60)


def _key(tmp_path: Path) -> Path:
    key = tmp_path / "swarm.key"
    key.write_text(bytes(range(1, 33)).hex() + "\n")
    key.chmod(0o600)
    return key


@pytest.mark.parametrize(("autopilot", "extra", "named", "says"), [
    ("px4", [], "PX4 1.15.0", "PX4 before v1.17 has no MAVLink signing"),
    ("px4", ["--firmware-version", "1.16.2"], "PX4 1.16.2", "PX4 before v1.17 has no MAVLink signing"),
    ("ardupilot", [], "ArduPilot 4.5.7", "SETUP_SIGNING"),  # no key set up on the vehicle
])
def test_a_key_and_an_unsigned_autopilot_fail_at_start_up_naming_stack_and_version(
        tmp_path: Path, autopilot: str, extra: list[str], named: str, says: str) -> None:
    key = _key(tmp_path)
    # the model holds the key too: PX4 before v1.17 ignores it; ArduPilot is started without one
    model_extra = (["--signing-key", str(key)] if autopilot == "px4" else []) + extra
    with start_vehicle_model(autopilot, extra=model_extra) as sitl, ControlClient(sitl.control_port) as ctl:
        t0 = time.monotonic()
        with pytest.raises(UnsignedAutopilotError) as err, open_link(sitl, signing_key_path=str(key)):
            pass
        assert time.monotonic() - t0 < 8.0  # diagnosed, not the 10 s wait for a signed heartbeat
        assert f"the autopilot ({named}, sysid 1) sends unsigned MAVLink" in str(err.value)
        assert says in str(err.value)
        assert err.value.system == 1 and err.value.version == named.split()[1]
        truth = ctl.truth(0)
        assert not truth["armed"] and not truth["links"][0]["signing"]


def test_a_px4_that_signs_is_used_signed(tmp_path: Path) -> None:
    """PX4 from v1.17 with the key provisioned: the link opens, and everything it hears is signed."""
    key = _key(tmp_path)
    extra = ["--signing-key", str(key), "--firmware-version", "1.18.0"]
    with start_vehicle_model("px4", extra=extra) as sitl, open_link(sitl, signing_key_path=str(key)) as link:
        link.set_message_interval("ATTITUDE", 10.0)  # a signed command: acknowledged
        assert link.autopilot is not None and link.autopilot.name == "PX4"
        assert link.health().unsigned_rejected == 0 and link.health().bad_signature == 0
        version = link.request_message("AUTOPILOT_VERSION")
        assert version.get_signed() and version.flight_sw_version == 0x011200FF  # 1.18.0, official


def test_forged_unsigned_heartbeats_do_not_refuse_a_vehicle_that_signs(tmp_path: Path) -> None:
    """A stranger on the companion's port sending unsigned PX4 heartbeats and versions, beside an ArduPilot
    that signs: the diagnosis waits long enough for the signed HEARTBEAT (1 Hz), which wins."""
    import socket
    import threading

    from pymavlink.dialects.v20 import ardupilotmega as mavlink2

    key = _key(tmp_path)
    with start_vehicle_model("ardupilot", extra=["--signing-key", str(key)]) as sitl:
        stop = threading.Event()
        forger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        enc = mavlink2.MAVLink(None, 1, 1)

        def forge() -> None:
            deadline = time.monotonic() + 30.0
            while not stop.is_set() and time.monotonic() < deadline:
                for msg in (enc.heartbeat_encode(2, 12, 0, 0, 3),
                            enc.autopilot_version_encode(0, 0x010F00FF, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 0)):
                    forger.sendto(msg.pack(enc), ("127.0.0.1", sitl.port))
                stop.wait(0.05)

        t = threading.Thread(target=forge, daemon=True)
        t.start()
        try:
            with open_link(sitl, signing_key_path=str(key)) as link:
                assert link.autopilot is not None and link.autopilot.name == "ArduPilot"
                assert link.health().unsigned_rejected > 0  # the forged ones: counted, not used
        finally:
            stop.set()
            t.join(2.0)
            forger.close()
