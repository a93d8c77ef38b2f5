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
