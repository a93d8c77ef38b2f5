"""The vehicle link against the real sitl_mock process, both flavours."""

from __future__ import annotations

import math
import os
import threading
import time
from pathlib import Path
from typing import Any

import pytest

from companion.vehicle import CommandError, ControlError, FailsafeConfigError, Px4Autopilot
from sitl_mock.control import ControlClient
from tests.harness import open_link, start_vehicle_model, wait_until

FLAVOURS = ["px4", "ardupilot"]


@pytest.mark.timeout(60)
@pytest.mark.parametrize("autopilot", FLAVOURS)
def test_connect_state_failsafe_and_commands(autopilot: str) -> None:
    with start_vehicle_model(autopilot) as sitl, open_link(sitl) as link, ControlClient(sitl.control_port) as ctl:
        assert link.autopilot is not None
        assert link.autopilot.name == ("PX4" if autopilot == "px4" else "ArduPilot")
        assert link.target_system == 1
        wait_until(lambda: link.state().has_position and link.state().gps_fix_type >= 3, 5.0)
        s = link.state()
        assert s.x_m is not None and s.y_m is not None and s.z_m is not None
        assert abs(s.x_m) < 0.5 and abs(s.y_m) < 0.5 and abs(s.z_m) < 0.5  # spawned at the origin
        assert not s.armed and s.landed_state == "ON_GROUND" and s.battery_voltage_v is not None
        assert link.health().connected
        report = link.check_failsafe()  # the flavour's defaults are acceptable
        assert not report.refused
        loss_param = "COM_OF_LOSS_T" if autopilot == "px4" else "GUID_TIMEOUT"
        ctl.set_param(0, loss_param, 30.0)
        with pytest.raises(FailsafeConfigError, match=loss_param):
            link.check_failsafe()
        assert link.check_failsafe(override=True).refused
        # two lost ACKs: the third try gets through
        ctl.set_fault(0, drop_ack_for=511, drop_ack_count=2)
        link.set_message_interval("ATTITUDE", 10.0)
        with pytest.raises(CommandError) as err:
            link.command(31999)  # not a command anyone knows
        assert err.value.result == 3  # UNSUPPORTED


@pytest.mark.timeout(60)
def test_the_start_up_check_reads_the_rc_data_link_and_battery_failsafes_from_the_vehicle() -> None:
    """docs/safety.md's table, on parameters read from the running vehicle (issue 21 item 1): PX4's RC-loss
    Disarm is refused unless RC loss cannot fire in OFFBOARD; ArduPilot's defaults warn that the GCS failsafe
    is off and name the battery failsafe that is then the last line, and that FS_THR_ENABLE needs a
    transmitter."""
    with start_vehicle_model("px4", params={"NAV_RCL_ACT": 6}) as sitl, open_link(sitl) as link, \
            ControlClient(sitl.control_port) as ctl:
        with pytest.raises(FailsafeConfigError, match="NAV_RCL_ACT = 6"):
            link.check_failsafe()
        ctl.set_param(0, "COM_RCL_EXCEPT", 4)  # RC loss ignored in OFFBOARD
        assert not link.check_failsafe().refused
    with start_vehicle_model("ardupilot", params={"FS_THR_ENABLE": 1}) as sitl, open_link(sitl) as link:
        report = link.check_failsafe()
        warned = {f.param: f for f in report.warnings}
        assert "BATT_FS_LOW_ACT = 0 (a warning only)" in warned["FS_GCS_ENABLE"].text
        assert "RC not found" in warned["FS_THR_ENABLE"].text and not report.refused


@pytest.mark.timeout(60)
@pytest.mark.parametrize("autopilot", FLAVOURS)
def test_telemetry_nothing_reads_is_turned_off_on_the_link(autopilot: str) -> None:
    """LOCAL_POSITION_NED and POSITION_TARGET_LOCAL_NED are streamed by default and read by nothing: the
    link turns them off at start-up, so they are neither sent nor dropped unparsed on arrival."""
    with start_vehicle_model(autopilot) as sitl, open_link(sitl) as link:
        wait_until(lambda: link.state().has_position, 5.0)
        time.sleep(0.5)  # what was in flight before the vehicle took the request
        dropped = link.dropped
        time.sleep(1.5)
        link.settle()
        assert link.dropped == dropped  # ~15 a second each while they were on
        s = link.state()
        assert s.has_position  # GLOBAL_POSITION_INT still comes
        # read by our own receive, which keeps the kernel's arrival stamp for the position
        assert link.receive_stamps and s.position_rx_s is not None and s.position_time_s is not None
        assert 0.0 <= s.position_time_s - s.position_rx_s < 0.5


@pytest.mark.timeout(60)
def test_a_commands_answer_is_read_at_once_though_the_loop_settles_seldom() -> None:
    """A companion slowed to 2 Hz settles its link every 0.5 s. An ACK left that long in the socket would time
    out every try (0.5 s apart): the receiver reads each frame as it comes, so no command is sent twice."""
    with start_vehicle_model("px4") as sitl, open_link(sitl) as link:
        link.settle()  # a loop that settled once, then never
        time.sleep(0.5)
        for _ in range(5):
            link.set_message_interval("ATTITUDE", 10.0)
            time.sleep(0.2)
        assert link.commands.resends == 0 and link.health().command_resends == 0


@pytest.mark.timeout(60)
def test_one_thread_reads_the_socket_and_nothing_is_set_for_the_process(monkeypatch: pytest.MonkeyPatch) -> None:
    """Commands, parameter reads, settles from the caller and a position watch: every read of the transport
    happens on the receiver thread, so does the watch's callback (but for a catch-up call when it is set),
    and opening the link sets no process-wide pymavlink switch."""
    monkeypatch.delenv("MAVLINK20", raising=False)
    with start_vehicle_model("ardupilot") as sitl, open_link(sitl) as link:
        assert "MAVLINK20" not in os.environ
        transport = link._transport
        assert transport is not None
        readers: set[str] = set()
        read = transport.read

        def recording_read() -> Any:
            readers.add(threading.current_thread().name)
            return read()

        monkeypatch.setattr(transport, "read", recording_read)
        positions: list[str] = []
        link.watch_positions(lambda: positions.append(threading.current_thread().name))
        assert wait_until(lambda: len(positions) >= 3, 3.0)
        link.watch_positions(None)
        link.set_message_interval("ATTITUDE", 10.0)
        assert link.read_params(["GUID_TIMEOUT"])["GUID_TIMEOUT"] == 3.0
        for _ in range(5):
            assert link.settle(1.0)
            time.sleep(0.05)
        assert readers == {"mavlink-rx"}
        # the watcher runs on the receiver, but once from the caller if a position came before it was set
        assert positions.count("mavlink-rx") >= 2 and set(positions) <= {"mavlink-rx", "MainThread"}
        assert positions.count("MainThread") <= 1 and positions[1:].count("MainThread") == 0


@pytest.mark.timeout(60)
def test_a_lossy_link_is_measured_from_sequence_gaps() -> None:
    """The vehicle model drops 20 % of frames each way: the link measures it from the sequence gaps (the
    companion then streams setpoints redundantly, ``app.redundant_setpoints``); a clean link measures 0."""
    with start_vehicle_model("px4", extra=["--loss", "20"]) as sitl, open_link(sitl) as link:
        for _ in range(40):  # 4 s of a 10 Hz tick settling the link
            link.settle()
            time.sleep(0.1)
        assert 0.1 <= link.health().loss_fraction <= 0.3, link.health().loss_fraction
        assert link.lossy
    with start_vehicle_model("px4") as sitl, open_link(sitl) as link:
        for _ in range(30):
            link.settle()
            time.sleep(0.1)
        assert link.health().loss_fraction == 0.0 and not link.lossy


@pytest.mark.timeout(90)
@pytest.mark.parametrize("autopilot", FLAVOURS)
def test_offboard_tracking_slow_controller_and_pilot_takeover(autopilot: str) -> None:
    with start_vehicle_model(autopilot) as sitl, open_link(sitl) as link, ControlClient(sitl.control_port) as ctl:
        link.check_failsafe(override=True)
        lost: list[str] = []
        link.on_control_lost.append(lost.append)
        link.takeoff(3.0, timeout_s=30.0)
        assert link.in_control and link.autopilot is not None and link.autopilot.in_our_mode(link.state())
        # velocity (swarm ENU) and yaw-rate tracking
        h0 = link.state().heading_rad or 0.0
        for _ in range(30):  # ~3 s of a 10 Hz controller
            link.set_velocity(1.5, -1.0, 0.0, 0.3)
            link.report_healthy()
            time.sleep(0.1)
        s = link.state()
        assert s.vx_m_s == pytest.approx(1.5, abs=0.3) and s.vy_m_s == pytest.approx(-1.0, abs=0.3)
        assert s.yaw_rate_rad_s == pytest.approx(0.3, abs=0.1)
        assert math.remainder((s.heading_rad or 0.0) - h0, 2 * math.pi) > 0.5  # clockwise, ~0.9 rad
        # a slow controller: one command, then nothing for 2 s; the stream keeps its rate
        sent0, link.streamer.max_gap_s = link.streamer.sent, 0.0
        link.set_velocity(0.0, 2.0, 0.0, 0.0, validity_s=0.5)
        time.sleep(2.0)
        assert link.streamer.sent - sent0 >= 30  # >= 15 Hz over 2 s (20 Hz configured)
        assert link.streamer.max_gap_s < 0.2
        assert link.streamer.last_sent.is_zero  # older than its validity -> zero velocity
        s = link.state()
        assert abs(s.vy_m_s or 0.0) < 0.3 and link.autopilot.in_our_mode(s)
        # pilot takeover: stop commanding, report, never switch back
        ctl.pilot_mode(0, "POSCTL" if autopilot == "px4" else "LOITER")
        wait_until(lambda: not link.in_control, 3.0)
        assert wait_until(lambda: bool(lost), 1.0) and link.takeover == lost[0]
        wait_until(lambda: not link.streamer.running, 1.0)
        sent1 = link.streamer.sent
        link.set_velocity(3.0, 0.0, 0.0, 0.0)
        time.sleep(1.5)
        assert link.streamer.sent == sent1
        assert not link.autopilot.in_our_mode(link.state())
        with pytest.raises(ControlError, match="taken over"):
            link.take_control()
        # an explicit operator start may take it back; then land
        link.take_control(after_takeover=True)
        assert link.in_control
        link.land()
        assert not link.in_control
        wait_until(lambda: link.state().landed_state in ("LANDING", "ON_GROUND"), 3.0)
        assert link.takeover is None  # our own mode change is not a takeover


@pytest.mark.timeout(60)
def test_px4_offboard_needs_our_setpoint_stream() -> None:
    """Asking PX4 for OFFBOARD without streaming is refused; take_control (which streams first) works."""
    with start_vehicle_model("px4") as sitl, open_link(sitl) as link:
        assert isinstance(link.autopilot, Px4Autopilot)
        with pytest.raises(CommandError):
            link.autopilot.set_mode(link, "OFFBOARD")
        link.take_control()
        assert link.in_control and link.state().mode == "OFFBOARD" and link.streamer.running
        link.hold()
        assert not link.in_control and link.state().mode == "AUTO_LOITER" and link.takeover is None


@pytest.mark.timeout(60)
def test_ardupilot_hold_stays_put_with_a_transmitter_at_low_throttle() -> None:
    """ArduPilot's LOITER flies the pilot's sticks (ModeLoiter::run): a transmitter left at low throttle
    makes it descend. The companion's hold (operator ``hold``, and the SIGTERM path, both ``link.hold``)
    must keep the height; a pilot who selects LOITER is a takeover (the test above)."""
    with start_vehicle_model("ardupilot", extra=["--rc", "present", "--rc-throttle", "0.1"]) as sitl, \
            open_link(sitl) as link, ControlClient(sitl.control_port) as ctl:
        link.check_failsafe(override=True)
        link.takeoff(8.0, timeout_s=30.0)
        link.hold()
        assert not link.in_control and link.takeover is None
        z0 = ctl.truth(0)["z"]
        time.sleep(3.0)
        tr = ctl.truth(0)
        assert tr["z"] == pytest.approx(z0, abs=0.5) and tr["mode"] == "BRAKE"


@pytest.mark.timeout(60)
def test_link_blackout_and_reconnection() -> None:
    with (
        start_vehicle_model("px4") as sitl,
        open_link(sitl, heartbeat_timeout_s=1.5) as link,
        ControlClient(sitl.control_port) as ctl,
    ):
        wait_until(lambda: link.health().connected, 3.0)
        ctl.set_fault(0, blackout_s=4.0)
        wait_until(lambda: not link.health().connected, 4.0)
        wait_until(lambda: link.health().connected, 8.0)
        assert link.health().reconnects == 1
        link.set_message_interval("ATTITUDE", 10.0)  # commands work again


@pytest.mark.timeout(60)
def test_signing_on_and_unsigned_sender_rejected(tmp_path: Path) -> None:
    key = tmp_path / "swarm.key"
    key.write_text(bytes(range(1, 33)).hex() + "\n")
    key.chmod(0o600)
    with start_vehicle_model("ardupilot", extra=["--signing-key", str(key)]) as sitl:
        with open_link(sitl, signing_key_path=str(key)) as link:
            link.set_message_interval("ATTITUDE", 10.0)  # signed command: acknowledged
            assert link.read_params(["GUID_TIMEOUT"])["GUID_TIMEOUT"] == 3.0
            assert link.health().unsigned_rejected == 0
        stored = int(Path(str(key) + ".timestamp").read_text())
        assert stored > 0
        # an unsigned sender on the same vehicle gets nothing done
        with open_link(sitl, command_tries=2, command_retry_s=0.3) as plain:
            with pytest.raises(CommandError) as err:
                plain.set_message_interval("ATTITUDE", 10.0)
            assert err.value.timed_out
            assert plain.read_params(["GUID_TIMEOUT"], tries=1)["GUID_TIMEOUT"] is None


@pytest.mark.timeout(60)
@pytest.mark.parametrize("autopilot", FLAVOURS)
def test_takeoff_whose_ack_is_lost_goes_on_when_the_resend_is_refused(autopilot: str) -> None:
    """The first NAV_TAKEOFF is carried out and its ACK lost; the resend meets a vehicle already climbing
    and is refused. The link sees the take-off happening and goes on (it used to give up on the ground)."""
    with start_vehicle_model(autopilot) as sitl, open_link(sitl) as link, ControlClient(sitl.control_port) as ctl:
        link.check_failsafe(override=True)
        ctl.set_fault(0, drop_ack_for=22, drop_ack_count=1)
        link.takeoff(3.0, timeout_s=30.0)
        z_m = link.state().z_m
        assert link.in_control and z_m is not None and z_m >= 2.5


@pytest.mark.timeout(60)
@pytest.mark.parametrize("autopilot", FLAVOURS)
def test_arm_and_takeoff_whose_acks_are_all_lost_are_judged_by_the_vehicle_state(autopilot: str) -> None:
    """Every ARM and NAV_TAKEOFF ACK lost (each command carried out): the armed flag and the climb decide."""
    with start_vehicle_model(autopilot) as sitl, open_link(sitl) as link, ControlClient(sitl.control_port) as ctl:
        link.check_failsafe(override=True)
        ctl.set_fault(0, drop_ack_for=400, drop_ack_count=-1)
        ctl.set_fault(0, drop_ack_for=22, drop_ack_count=-1)
        link.takeoff(3.0, timeout_s=30.0)
        assert link.in_control and link.state().armed and (link.state().z_m or 0.0) >= 2.5


@pytest.mark.timeout(60)
@pytest.mark.parametrize("autopilot", FLAVOURS)
def test_mode_change_whose_acks_are_all_lost_is_judged_by_the_heartbeat(autopilot: str) -> None:
    """Under 20 % loss each way, 4 tries all lose the command or its ACK 1.7 % of the time (a drone once
    stayed in the autopilot's hold after its take-off that way). The mode change was carried out; the
    HEARTBEAT shows it, and taking control goes on."""
    with start_vehicle_model(autopilot) as sitl, open_link(sitl) as link, ControlClient(sitl.control_port) as ctl:
        link.check_failsafe(override=True)
        link.takeoff(3.0, timeout_s=30.0)
        assert link.autopilot is not None
        link.hold()
        ctl.set_fault(0, drop_ack_for=176, drop_ack_count=-1)  # every DO_SET_MODE ACK lost
        link.take_control()
        assert link.in_control and link.autopilot.in_our_mode(link.state())
