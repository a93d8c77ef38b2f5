"""MAVLink 2 signing and every fault of the control interface (pymavlink, subprocess)."""

from __future__ import annotations

import math
import socket
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from sitl_mock.control import ControlClient, ControlError
from tests.harness import VehicleModel, wait_until
from tests.sitl_mock.integration.mav import PX4_OFFBOARD, PX4_POSCTL, MavClient

pytestmark = pytest.mark.timeout(90)
ACCEPTED, TEMP_REJECTED = 0, 1
KEY = bytes(range(32))


def _local_port(sp: VehicleModel) -> int:
    return int(sp.args[sp.args.index("--local-port-base") + 1])


def _keyfile(tmp_path: Path) -> Path:
    keyfile = tmp_path / "key.hex"
    keyfile.write_text(KEY.hex() + "\n")
    return keyfile


@pytest.mark.parametrize(("autopilot", "version"), [("ardupilot", None), ("px4", "1.18.0")])
def test_signing(vehicle_models: Callable[..., VehicleModel], mav_factory: Callable[..., MavClient],
                 tmp_path: Path, autopilot: str, version: str | None) -> None:
    """A release that can sign (ArduPilot; PX4 from v1.17), with the key provisioned: signs all it sends,
    rejects every unsigned or wrongly signed command."""
    extra = ["--signing-key", str(_keyfile(tmp_path))] + (["--firmware-version", version] if version else [])
    sp = vehicle_models(autopilot=autopilot, extra=extra)
    good = mav_factory(sp.ports[0], key=KEY)
    hb = good.wait_heartbeat()
    assert hb.get_signed()  # the vehicle signs what it sends
    if autopilot == "ardupilot":
        assert good.command(176, 1, 4).result == ACCEPTED  # GUIDED: ArduPilot arms there
    ack = good.command(400, 1)
    assert ack is not None and ack.result == ACCEPTED
    with ControlClient(sp.control_port) as cc:
        before = cc.truth(0)["links"][0]
        # unsigned and wrongly signed frames from another address: rejected, counted, reply address kept
        from pymavlink.dialects.v20 import common as mavlink2

        attacker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        attacker.bind(("127.0.0.1", 0))
        try:
            enc = mavlink2.MAVLink(None, 250, 190)
            disarm = enc.command_long_encode(1, 1, 400, 0, 0, 21196, 0, 0, 0, 0, 0)
            attacker.sendto(disarm.pack(enc), ("127.0.0.1", _local_port(sp)))
            bad = mavlink2.MAVLink(None, 250, 190)
            bad.signing.secret_key = bytes(32)
            bad.signing.sign_outgoing = True
            bad.signing.timestamp = int((time.time() - 1420070400) * 100_000)
            attacker.sendto(disarm.pack(bad), ("127.0.0.1", _local_port(sp)))
            wait_until(lambda: cc.truth(0)["links"][0]["rx_badsig_rejected"] >= 1, 2.0)
            after = cc.truth(0)["links"][0]
            assert after["rx_unsigned_rejected"] == before["rx_unsigned_rejected"] + 1
            assert after["remote"] == before["remote"]  # replies still go to the signed client
            assert cc.truth(0)["armed"]  # the forged disarm did nothing
        finally:
            attacker.close()
    # an unsigned client on the same port still hears the (signed) telemetry but gets no command through
    good.close()
    plain = mav_factory(sp.ports[0])
    assert plain.recv("HEARTBEAT", 3) is not None
    assert plain.command(400, 0, 21196, timeout_s=1.5) is None  # forced disarm: no ACK, not executed
    with ControlClient(sp.control_port) as cc:
        assert cc.truth(0)["armed"]
        assert cc.truth(0)["links"][0]["rx_unsigned_rejected"] >= 2
        assert cc.truth(0)["links"][0]["signing"]


@pytest.mark.parametrize("version", [None, "1.16.2"])
def test_px4_before_1_17_has_no_signing_and_ignores_the_key(
        vehicle_models: Callable[..., VehicleModel], mav_factory: Callable[..., MavClient], tmp_path: Path,
        version: str | None) -> None:
    """PX4 v1.14-v1.16 have no signing code: with the key given, everything still goes out unsigned, and
    unsigned and signed frames alike are taken (the signature unchecked), as MAVLink's C library does with
    no signing struct. AUTOPILOT_VERSION says which release it is."""
    extra = ["--signing-key", str(_keyfile(tmp_path))] + (["--firmware-version", version] if version else [])
    sp = vehicle_models(autopilot="px4", extra=extra)
    signed = mav_factory(sp.ports[0], key=KEY)
    signed.mav.signing.allow_unsigned_callback = lambda _mav, _msgid: True  # signs, but hears the unsigned
    hb = signed.wait_heartbeat()
    assert not hb.get_signed()
    av = signed.recv("AUTOPILOT_VERSION", 3) if signed.command(512, 148).result == ACCEPTED else None
    assert av is not None and av.flight_sw_version == (0x010F00FF if version is None else 0x011002FF)
    assert not av.get_signed()
    with ControlClient(sp.control_port) as cc:
        assert not cc.truth(0)["links"][0]["signing"]
        signed.close()
        plain = mav_factory(sp.ports[0])  # no key at all: taken the same
        plain.wait_heartbeat()
        ack = plain.command(400, 1)
        assert ack is not None and ack.result == ACCEPTED and not ack.get_signed()
        wait_until(lambda: cc.truth(0)["armed"], 2.0)
        link = cc.truth(0)["links"][0]
        assert link["rx_unsigned_rejected"] == 0 and link["rx_badsig_rejected"] == 0
    assert "no MAVLink signing: --signing-key ignored" in sp.child.tail(100_000)


def test_a_bad_firmware_version_is_refused_naming_it() -> None:
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-m", "sitl_mock", "--firmware-version", "1.15", "--gcs-port", "0"],
                         capture_output=True, text=True, timeout=30)
    assert out.returncode == 2
    assert "--firmware-version" in out.stderr and "MAJOR.MINOR.PATCH" in out.stderr


def test_loss_blackout_latency(vehicle_models: Callable[..., VehicleModel],
                               mav_factory: Callable[..., MavClient]) -> None:
    sp = vehicle_models(autopilot="px4")
    c = mav_factory(sp.ports[0])
    c.wait_heartbeat()
    with ControlClient(sp.control_port) as cc:
        cc.set_fault(0, loss_pct=100)
        c.drain()
        time.sleep(0.2)
        c.drain()
        assert c.recv("HEARTBEAT", 1.5) is None
        cc.set_fault(0, loss_pct=0, blackout_s=1.0)
        t0 = time.monotonic()
        c.drain()
        assert c.recv("ATTITUDE", 0.5) is None
        assert c.recv("ATTITUDE", 2.0) is not None
        assert 0.8 < time.monotonic() - t0 < 1.5
        cc.set_fault(0, latency_ms=250)
        time.sleep(0.4)
        t0 = time.monotonic()
        ack = c.command(512, 148)
        rtt = time.monotonic() - t0
        assert ack is not None and rtt >= 0.5  # 250 ms each way
        cc.clear_faults(0)
        t0 = time.monotonic()
        assert c.command(512, 148) is not None
        assert time.monotonic() - t0 < 0.3
        cc.set_fault(0, loss_pct=30)
        time.sleep(1.0)
        links = cc.truth(0)["links"][0]
        assert links["tx_dropped"] > 0
        with pytest.raises(ControlError):
            cc.set_fault(5, loss_pct=1)


def test_gps_loss(vehicle_models: Callable[..., VehicleModel], mav_factory: Callable[..., MavClient]) -> None:
    sp = vehicle_models(autopilot="px4", extra=["--speed", "3"])
    c = mav_factory(sp.ports[0])
    c.wait_heartbeat()
    with ControlClient(sp.control_port) as cc:
        cc.set_fault(0, gps_loss=True)
        c.drain()
        gps = c.recv("GPS_RAW_INT", 3)
        assert gps is not None and gps.fix_type < 2
        c.drain()
        assert c.recv("GLOBAL_POSITION_INT", 1.0) is None  # no global position without GPS
        assert c.command(400, 1).result == TEMP_REJECTED  # arming refused without a fix
        cc.set_fault(0, gps_loss=False)
        assert c.command(400, 1).result == ACCEPTED
        assert c.command(22, *([math.nan] * 7)).result == ACCEPTED
        wait_until(lambda: cc.truth(0)["z"] > 2.0, 10.0)
        cc.set_fault(0, gps_loss=True)
        wait_until(lambda: cc.truth(0)["mode"] == "AUTO.LAND", 5.0)  # position lost: land
        assert cc.truth(0)["failsafe"] == "GPS lost"


def test_gimbal_stuck_and_dropped_ack_and_pilot(vehicle_models: Callable[..., VehicleModel],
                                                mav_factory: Callable[..., MavClient]) -> None:
    sp = vehicle_models(autopilot="px4")
    c = mav_factory(sp.ports[0])
    c.wait_heartbeat()
    with ControlClient(sp.control_port) as cc:
        assert c.command(1001, -2, -2, -1, -1, 0, 0, 0).result == ACCEPTED
        cc.set_fault(0, gimbal_stuck=True)
        assert c.command(1000, -30, 0, math.nan, math.nan, 12, 0, 0).result == ACCEPTED
        time.sleep(0.6)
        assert cc.truth(0)["gimbal_joints_deg"]["pitch"] == pytest.approx(-90.0)
        cc.set_fault(0, gimbal_stuck=False)
        wait_until(lambda: abs(cc.truth(0)["gimbal_joints_deg"]["pitch"] + 30) < 0.1, 3.0)
        # the ACK of the next ARM command is dropped, the command still takes effect
        cc.set_fault(0, drop_ack_for=400, drop_ack_count=1)
        assert c.command(400, 1, timeout_s=1.0) is None
        assert cc.truth(0)["armed"]
        assert c.command(400, 1).result == ACCEPTED  # the retry is acknowledged
        # a pilot takes over out of OFFBOARD: reported in HEARTBEAT
        for _ in range(5):
            c.send_velocity(0, 0, 0)
            time.sleep(0.05)
        assert c.command(176, 129, 6, 0).result == ACCEPTED
        assert c.recv("HEARTBEAT", 3, lambda m: m.get_srcComponent() == 1 and m.custom_mode == PX4_OFFBOARD)
        r = cc.pilot_mode(0, "POSCTL")
        assert r["result"] == ACCEPTED and r["mode"] == "POSCTL"
        c.send_velocity(0, 0, 0)  # the stream goes on; the vehicle stays where the pilot put it
        assert c.recv("HEARTBEAT", 3, lambda m: m.get_srcComponent() == 1 and m.custom_mode == PX4_POSCTL)
        with pytest.raises(ControlError):
            cc.pilot_mode(0, "NOT_A_MODE")


@pytest.mark.timeout(60)
def test_truths_of_every_vehicle_at_one_instant(vehicle_models: Callable[..., VehicleModel]) -> None:
    """What the sim's monitor samples: one request, one simulated instant, only the fields asked for; a
    reply too big for a datagram is a named error, not a silence."""
    sp = vehicle_models(autopilot="px4", instances=48)
    with ControlClient(sp.control_port) as cc:
        rows = cc.truths(["t", "x", "y", "instance", "no_such_field"])
        assert [r["instance"] for r in rows] == list(range(48))
        ts = [r["t"] for r in rows]
        assert max(ts) - min(ts) < 0.01  # one instant (between two physics steps: the clock reads on)
        assert all(set(r) == {"t", "x", "y", "instance"} for r in rows)
        assert rows[5]["x"] == cc.truth(5)["x"]  # on the ground: the same as the one-vehicle request
        with pytest.raises(ControlError, match="over one datagram"):
            cc.truths()  # 48 full records do not fit
        with pytest.raises(ControlError, match="fields"):
            cc.request("truths", fields="x")


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_dropped_reply_to_request_message(vehicle_models: Callable[..., VehicleModel],
                                          mav_factory: Callable[..., MavClient], autopilot: str) -> None:
    """The test faults ``drop_reply_for`` (the REQUEST_MESSAGE is acknowledged and the message it asked for is
    not sent, once per count; the next request is answered) and ``drop_sent_for`` (any sending of it)."""
    sp = vehicle_models(autopilot=autopilot)
    c = mav_factory(sp.ports[0])
    c.wait_heartbeat()
    version = 148  # AUTOPILOT_VERSION
    with ControlClient(sp.control_port) as cc:
        assert cc.set_fault(0, drop_reply_for=version, drop_reply_count=1)["drop_reply_for"] == {"148": 1}
        assert c.command(512, version).result == ACCEPTED
        assert c.recv("AUTOPILOT_VERSION", 1.0) is None
        assert cc.truth(0)["faults"]["drop_reply_for"] == {}  # consumed
        assert c.command(512, version).result == ACCEPTED
        assert c.recv("AUTOPILOT_VERSION", 2.0) is not None
        cc.set_fault(0, drop_reply_for=version, drop_reply_count=-1)
        c.command(512, version)
        assert c.recv("AUTOPILOT_VERSION", 1.0) is None
        assert cc.clear_faults(0)["drop_reply_for"] == {}
        # drop_sent_for: the next sending, whatever sends it (here a reply), is lost; the one after is not
        assert cc.set_fault(0, drop_sent_for=version, drop_sent_count=1)["drop_sent_for"] == {"148": 1}
        assert c.command(512, version).result == ACCEPTED
        assert c.recv("AUTOPILOT_VERSION", 1.0) is None
        assert c.command(512, version).result == ACCEPTED
        assert c.recv("AUTOPILOT_VERSION", 2.0) is not None
        cc.set_fault(0, drop_sent_for=version, drop_sent_count=-1)
        assert cc.clear_faults(0)["drop_sent_for"] == {}
