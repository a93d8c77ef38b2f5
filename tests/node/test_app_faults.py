"""The companion app's tick under faults: NaN or absurd telemetry and stale inputs lead to hold, never to
commands; a mode change named by its system_status, never taken back; a governed rate; a stagger's handover (``companion.node.app``)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import pytest

from companion.node.states import FlightState, status_mode
from companion.record.format import read_records
from tests.node.fakes import FakeLink, make_app, paused_details


def test_good_telemetry_is_acted_on(tmp_path: Path) -> None:  # the positive control of the tests below
    link = FakeLink()
    app = make_app(tmp_path, link)
    app._tick(100.1, 0.1)
    assert app.node.published == 1
    assert math.hypot(*link.commands[-1][:2]) > 0.1
    assert link.sent_now == len(link.commands) == 1  # sent by the tick itself, not left to the streamer


def test_a_governed_slower_rate_reaches_the_command_validity_the_receiver_and_the_record(tmp_path: Path) -> None:
    from companion.node.governor import RateChange

    link = FakeLink()
    app = make_app(tmp_path, link)
    app._tick(100.1, 0.1)
    assert link.validities[-1] == pytest.approx(0.5)  # at the nominal 10 Hz: 0.5 s
    app.loop_runner.period_s = 0.5  # what FixedRateLoop does on a change, before it reports it
    app._on_rate_change(RateChange(2.5, 2.0, "late"))
    assert link.tick_periods == [pytest.approx(0.5)]  # the receiver's read before each tick follows it
    app._tick(100.6, 0.5)
    assert link.validities[-1] == pytest.approx(0.75)  # a command outlives the period it must cover
    assert math.hypot(*link.commands[-1][:2]) > 0.1
    assert app.record is not None
    app.record.close()
    assert [r["detail"] for r in read_records(tmp_path / "rec.jsonl") if r.get("event") == "tick_rate"] == [
        "2.5 -> 2 Hz (late)"]


@pytest.mark.parametrize(("field", "value", "reason"), [
    ("x_m", math.nan, "x = nan"), ("z_m", math.inf, "z = inf"), ("vx_m_s", 500.0, "vx = 500.0"),
    ("y_m", 2.0e6, "y = 2000000.0"), ("z_m", -5000.0, "z = -5000.0"), ("heading_rad", 40.0, "yaw = 40.0"),
])
def test_nan_or_absurd_telemetry_holds_and_is_never_published(tmp_path: Path, field: str, value: float,
                                                              reason: str) -> None:
    link = FakeLink(**{field: value})
    app = make_app(tmp_path, link)
    for k in range(5):
        app._tick(100.1 + 0.1 * k, 0.1)
    assert link.commands and all(c == (0.0, 0.0, 0.0, 0.0) for c in link.commands)
    assert app.node.published == 0
    assert paused_details(tmp_path, app) == [f"implausible telemetry: {reason}"]  # reported once


@pytest.mark.parametrize(("spoil", "reason"), [
    (lambda app, link: setattr(link, "position_age_s", 2.0), "telemetry stale"),
    (lambda app, link: setattr(link, "connected", False), "autopilot link lost"),
    (lambda app, link: setattr(app, "_mesh_silent", True), "mesh silent"),
])
def test_stale_inputs_hold_then_resume(tmp_path: Path, spoil: Any, reason: str) -> None:
    link = FakeLink()
    app = make_app(tmp_path, link)
    spoil(app, link)
    for k in range(5):
        app._tick(100.1 + 0.1 * k, 0.1)
    assert all(c == (0.0, 0.0, 0.0, 0.0) for c in link.commands) and app.paused_reason == reason
    link.position_age_s, link.connected, app._mesh_silent = 0.0, True, False
    app._tick(101.0, 0.1)
    assert app.paused_reason is None and math.hypot(*link.commands[-1][:2]) > 0.1
    assert paused_details(tmp_path, app) == [reason]


@pytest.mark.parametrize(("system_status", "state"), [
    (5, "autopilot_failsafe"),   # MAV_STATE_CRITICAL: the autopilot's own failsafe
    (6, "autopilot_failsafe"),   # EMERGENCY
    (8, "autopilot_failsafe"),   # FLIGHT_TERMINATION
    (4, "taken_over"),           # ACTIVE: a pilot or a ground station
    (7, "taken_over"),           # POWEROFF: a commanded shutdown, not a failsafe (MAVLink's MAV_STATE)
    (3, "taken_over"),           # STANDBY
])
@pytest.mark.parametrize("outage_ago_s", [None, 0.5])
def test_any_mode_change_ends_control_named_by_the_system_status_it_came_with(
        tmp_path: Path, system_status: int, state: str, outage_ago_s: float | None) -> None:
    from companion.vehicle.state import ControlLost

    link = FakeLink()
    app = make_app(tmp_path, link)
    if outage_ago_s is not None:  # an outage just before: it changes nothing
        link.connected = False
        app._tick(100.0 - outage_ago_s, 0.1)
        link.connected = True
    link.in_control = False  # the link saw the mode change and stopped commanding
    app._on_takeover(ControlLost("AUTO_LOITER", system_status))
    assert app.state is FlightState(state)
    assert status_mode(app.state, app.paused_reason is not None) == state
    # the link is fresh again: the companion never takes control back on its own, and still publishes its
    # position for its neighbours
    sent, published = len(link.commands), app.node.published
    for k in range(5):
        app._tick(100.1 + 0.1 * k, 0.1)
    assert app._actions.empty() and len(link.commands) == sent
    assert app.node.published == published + 5
    assert app.record is not None
    app.record.close()
    details = [r["detail"] for r in read_records(tmp_path / "rec.jsonl") if r.get("event") == "state"]
    assert details[-1].startswith(state) and "AUTO_LOITER" in details[-1], details


def test_a_stagger_waiting_for_its_handover_holds_instead_of_crashing(tmp_path: Path) -> None:
    link = FakeLink()
    app = make_app(tmp_path, link)
    app.state, app._stagger = FlightState.STAGGERING, (25.0, "land")
    link.values["z_m"] = 24.5  # reached: the handover is queued, the action worker has not run it yet
    for k in range(3):
        app._tick(100.1 + 0.1 * k, 0.1)
    assert app._actions.get_nowait() == ("handover", "land")
    assert link.commands == [(0.0, 0.0, 0.0, 0.0)] * 3
