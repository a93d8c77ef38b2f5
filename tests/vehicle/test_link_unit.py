"""VehicleLink parts that need no vehicle: heartbeat gating on application health, refusing bad input."""

from __future__ import annotations

import time

import pytest

from companion.vehicle import GeodeticOrigin, LinkConfig, VehicleLink, VehicleLinkError


def make(**kw: object) -> VehicleLink:
    return VehicleLink(LinkConfig("udpin://127.0.0.1:1", GeodeticOrigin(0.0, 0.0), **kw))  # type: ignore[arg-type]


def test_heartbeat_gated_on_application_health() -> None:
    link = make(health_timeout_s=0.2)
    assert link.application_healthy
    time.sleep(0.3)  # the application stopped reporting
    assert not link.application_healthy
    link.report_healthy()
    assert link.application_healthy
    link.report_unhealthy()
    assert not link.application_healthy
    assert make(health_timeout_s=None).application_healthy


def test_not_open_link_refuses_to_send() -> None:
    link = make()
    with pytest.raises(VehicleLinkError):
        link.send("heartbeat_send", 18, 8, 0, 0, 4)
    with pytest.raises(VehicleLinkError):
        link.take_control()
    link.set_velocity(1.0, 0.0, 0.0, 0.0)  # not in control: ignored
    assert link.streamer.last_sent.is_zero and not link.streamer.running


def test_bad_connection_string_refused() -> None:
    with pytest.raises(ValueError):
        VehicleLink(LinkConfig("14540", GeodeticOrigin(0.0, 0.0)))


@pytest.mark.parametrize(("system_status", "failsafe"), [(5, True), (6, True), (8, True), (4, False), (7, False)])
def test_a_mode_change_we_did_not_command_carries_the_system_status_of_its_heartbeat(
        system_status: int, failsafe: bool) -> None:
    from companion.vehicle.autopilot import autopilot_for
    from companion.vehicle.state import ControlLost
    from tests.vehicle.fakes import FakeMsg

    link = make()
    link.autopilot = autopilot_for(12)  # PX4
    link._tracker.mode_namer = link.autopilot.mode_name
    link._in_control = True
    lost: list[ControlLost] = []
    link.on_control_lost.append(lost.append)
    # PX4 AUTO_LOITER, armed, with the system_status the autopilot put in this very heartbeat
    link._tracker.update(FakeMsg("HEARTBEAT", base_mode=128 | 1, custom_mode=0x03040000,
                                 system_status=system_status))
    link._watch_mode()
    assert not link.in_control
    assert lost == [ControlLost("AUTO_LOITER", system_status)] and link.takeover == lost[0]
    assert lost[0].by_failsafe is failsafe


def test_setpoints_stop_after_a_silence_of_the_autopilot_until_the_next_take_control() -> None:
    """PX4 returns to OFFBOARD by itself when setpoints reach it after its offboard-loss fallback: a link
    silent for longer than the limit stops them for good (docs/safety.md, "The autopilot link drops")."""
    from companion.vehicle.setpoints import ZERO_COMMAND, ned_velocity_fields

    link = make()
    sent: list[object] = []
    link.send = lambda *a: sent.append(a)  # type: ignore[method-assign]
    link.target_system, link._in_control = 1, True

    class Receiver:  # the socket was last read just now
        @property
        def last_read_s(self) -> float:
            return time.monotonic()

    link._receiver = Receiver()  # type: ignore[assignment]
    link.stop_streaming_after_silence(0.2)
    link._last_autopilot_frame_s = time.monotonic()
    link._send_position_target(ned_velocity_fields(ZERO_COMMAND))
    assert len(sent) == 1 and not link.streaming_stopped_by_silence
    link._last_autopilot_frame_s = time.monotonic() - 0.3  # nothing heard for 0.3 s
    link._send_position_target(ned_velocity_fields(ZERO_COMMAND))
    assert len(sent) == 1 and link.streaming_stopped_by_silence
    link._last_autopilot_frame_s = time.monotonic()  # the link is back: still nothing sent
    link._send_position_target(ned_velocity_fields(ZERO_COMMAND))
    assert len(sent) == 1
    link.stop_streaming_after_silence(None)  # ArduPilot: GUIDED's timeout changes no mode, never stops
    link._silenced = False
    link._last_autopilot_frame_s = time.monotonic() - 10.0
    link._send_position_target(ned_velocity_fields(ZERO_COMMAND))
    assert len(sent) == 2


def test_a_receiver_starved_of_cpu_is_no_silence_of_the_autopilot() -> None:
    """The frames may be waiting in the socket: silence counts only once a read has found nothing."""
    from companion.vehicle.setpoints import ZERO_COMMAND, ned_velocity_fields

    link = make()
    sent: list[object] = []
    link.send = lambda *a: sent.append(a)  # type: ignore[method-assign]
    link.target_system, link._in_control = 1, True
    last_read = time.monotonic() - 1.0

    class Receiver:  # starved: it last read the socket a second ago
        @property
        def last_read_s(self) -> float:
            return last_read

    link._receiver = Receiver()  # type: ignore[assignment]
    link.stop_streaming_after_silence(0.2)
    link._last_autopilot_frame_s = last_read - 0.01  # the last frame it read came just before that read
    link._send_position_target(ned_velocity_fields(ZERO_COMMAND))
    assert len(sent) == 1 and not link.streaming_stopped_by_silence
