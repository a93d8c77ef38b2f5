"""Fault handling at unit level: NaN or absurd telemetry and stale inputs lead to hold, never to commands;
the outage/takeover distinction; stuck-gimbal detection; the test-only mesh fault injection."""

from __future__ import annotations

import math
import time
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pytest

from companion.coverage.camera import CameraSpec
from companion.node.app import CompanionApp
from companion.node.clock import VirtualClock
from companion.node.config import parse_config
from companion.node.mesh_faults import LossyPublisher
from companion.node.states import FlightState
from companion.node.tick import STUCK_AFTER_S, AxisWatch, ControlCore, ReadBack, parse_operator_map
from companion.record.format import RecordWriter, read_records
from tests.node.helpers import good_config

ORIGIN = (47.397742, 8.545594, 488.0)
MAP = SimpleNamespace(version=(1, 1), region=((-200.0, -200.0), (200.0, -200.0), (200.0, 200.0), (-200.0, 200.0)),
                      density={"gaussian": [{"weight": 1.0, "center": [20.0, 40.0], "scale": [20.0, 40.0]}]},
                      baseline=1000.0, gsd_cm=None, aoi_threshold=math.exp(-1), target_coverage=0.95)
GOOD = {"x_m": 0.0, "y_m": 10.0, "z_m": 40.0, "vx_m_s": 0.0, "vy_m_s": 0.0, "vz_m_s": 0.0, "heading_rad": 0.0}


class FakeLink:
    """What ``CompanionApp._tick`` uses of a ``VehicleLink``; records every velocity command."""

    def __init__(self, **state: Any) -> None:
        self.values = {**GOOD, **state}
        self.position_age_s = 0.0
        self.connected = True
        self.in_control = True
        self.commands: list[tuple[float, float, float, float]] = []
        self.streamer = SimpleNamespace(max_gap_s=0.05, lossy=False)
        self.receive_stamps = True
        self.lossy = False  # frames lost on the way from the vehicle (VehicleLink.lossy)
        self.autopilot = SimpleNamespace(hold_mode="AUTO_LOITER")
        self.position_updates = 0
        self.sent_now = 0  # commands the tick sent at once (send_now) rather than left to the streamer
        self.validities: list[float] = []  # each command's validity_s
        self.poll_intervals: list[float] = []  # VehicleLink.set_poll_interval calls

    def state(self) -> SimpleNamespace:
        at = time.monotonic() - self.position_age_s  # received and decoded at once (a stamped UDP link)
        return SimpleNamespace(**self.values, position_time_s=at, position_rx_s=at)

    def health(self) -> SimpleNamespace:
        return SimpleNamespace(connected=self.connected, heartbeat_age_s=0.1)

    def report_healthy(self) -> None:
        pass

    def drain(self) -> None:
        pass

    def set_velocity(self, vx: float, vy: float, vz: float, yaw_rate: float, validity_s: float = 0.5,
                     send_now: bool = False) -> None:
        self.commands.append((vx, vy, vz, yaw_rate))
        self.validities.append(validity_s)
        self.sent_now += int(send_now)

    def set_poll_interval(self, seconds: float) -> None:
        self.poll_intervals.append(seconds)


class FakeNode:
    """The mesh node: counts published states, no neighbours."""

    def __init__(self) -> None:
        self.published = 0
        self.neighbours = SimpleNamespace(coverage_neighbours=lambda fp, now: [],
                                          avoidance_neighbours=lambda pos, r, now, kind: [])

    def publish_state(self, **kw: Any) -> None:
        self.published += 1

    def now(self) -> float:
        return 0.0

    def drain_states(self) -> int:
        return 0


def _app(tmp_path: Path, link: FakeLink) -> CompanionApp:
    cfg = parse_config(good_config(drone={"id": 1, "free": ["x", "y", "z"]}), "d.toml")
    app = CompanionApp(cfg, clock=VirtualClock(100.0))
    app.link, app.node = link, FakeNode()
    app.core = ControlCore(cfg, CameraSpec(), frozenset({"x", "y", "z", "yaw"}), cfg.limits)
    app.core.set_map(parse_operator_map(MAP, cfg.geofence, ORIGIN))
    app.record = RecordWriter(tmp_path / "rec.jsonl")
    app.state, app.paused_reason = FlightState.COVERING, None
    return app


def _paused(tmp_path: Path, app: CompanionApp) -> list[str]:
    assert app.record is not None
    app.record.close()
    return [r["detail"] for r in read_records(tmp_path / "rec.jsonl") if r.get("event") == "paused"]


def test_good_telemetry_is_acted_on(tmp_path: Path) -> None:  # the positive control of the tests below
    link = FakeLink()
    app = _app(tmp_path, link)
    app._tick(100.1, 0.1)
    assert app.node.published == 1
    assert math.hypot(*link.commands[-1][:2]) > 0.1
    assert link.sent_now == len(link.commands) == 1  # sent by the tick itself, not left to the streamer


def test_a_governed_slower_rate_reaches_the_command_validity_the_reader_and_the_record(tmp_path: Path) -> None:
    from companion.node.governor import RateChange

    link = FakeLink()
    app = _app(tmp_path, link)
    app._tick(100.1, 0.1)
    assert link.validities[-1] == pytest.approx(0.5)  # at the nominal 10 Hz: 0.5 s
    app.loop_runner.period_s = 0.5  # what FixedRateLoop does on a change, before it reports it
    app._on_rate_change(RateChange(2.5, 2.0, "late"))
    assert link.poll_intervals == [pytest.approx(0.75)]  # 1.5 periods: the reader follows the slower tick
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
    app = _app(tmp_path, link)
    for k in range(5):
        app._tick(100.1 + 0.1 * k, 0.1)
    assert link.commands and all(c == (0.0, 0.0, 0.0, 0.0) for c in link.commands)
    assert app.node.published == 0
    assert _paused(tmp_path, app) == [f"implausible telemetry: {reason}"]  # reported once


@pytest.mark.parametrize(("spoil", "reason"), [
    (lambda app, link: setattr(link, "position_age_s", 2.0), "telemetry stale"),
    (lambda app, link: setattr(link, "connected", False), "autopilot link lost"),
    (lambda app, link: setattr(app, "_mesh_silent", True), "mesh silent"),
])
def test_stale_inputs_hold_then_resume(tmp_path: Path, spoil: Any, reason: str) -> None:
    link = FakeLink()
    app = _app(tmp_path, link)
    spoil(app, link)
    for k in range(5):
        app._tick(100.1 + 0.1 * k, 0.1)
    assert all(c == (0.0, 0.0, 0.0, 0.0) for c in link.commands) and app.paused_reason == reason
    link.position_age_s, link.connected, app._mesh_silent = 0.0, True, False
    app._tick(101.0, 0.1)
    assert app.paused_reason is None and math.hypot(*link.commands[-1][:2]) > 0.1
    assert _paused(tmp_path, app) == [reason]


@pytest.mark.parametrize(("outage_ago_s", "mode", "taken_over"), [
    (None, "AUTO_LOITER", True),     # no outage: a Hold switch is someone's decision
    (1.0, "POSCTL", True),           # after an outage, but not the autopilot's hold: a pilot
    (1.0, "AUTO_LOITER", False),     # the autopilot's own offboard-loss Hold after our link dropped
    (10.0, "AUTO_LOITER", True),     # long after the outage: not its failsafe
])
def test_a_hold_right_after_an_outage_is_the_autopilots_failsafe_else_a_takeover(
        tmp_path: Path, outage_ago_s: float | None, mode: str, taken_over: bool) -> None:
    app = _app(tmp_path, FakeLink())
    app._last_outage_t = None if outage_ago_s is None else app.clock.now() - outage_ago_s
    app._on_takeover(mode)
    assert (app.state is FlightState.TAKEN_OVER) == taken_over
    assert (app._failsafe_mode == mode) == (not taken_over)


def test_a_failsafe_hold_is_taken_back_only_once_the_link_is_fresh(tmp_path: Path) -> None:
    link = FakeLink()
    app = _app(tmp_path, link)
    app._last_outage_t = app.clock.now()
    link.in_control = False  # the link saw the mode change
    app._on_takeover("AUTO_LOITER")
    link.connected = False
    app._tick(100.1, 0.1)
    assert app._actions.empty() and not link.commands
    link.connected = True
    app._tick(100.2, 0.1)
    assert app._actions.get_nowait() == ("retake", "AUTO_LOITER")
    assert not link.commands  # nothing commanded until control is back


def test_axis_watch_flags_an_axis_that_does_not_follow_and_never_one_that_does() -> None:
    stuck, follows = AxisWatch(), AxisWatch()
    flagged: list[bool] = []
    for k in range(int(STUCK_AFTER_S / 0.1) + 3):
        target = 0.1 + 0.01 * k
        flagged.append(stuck.update(target, 0.0, 0.1))
        assert not follows.update(target, target - 0.02, 0.1)  # lags 1.1°, but moves
    assert flagged[-1] and not any(flagged[: int(STUCK_AFTER_S / 0.1)])


def test_core_drops_a_stuck_gimbal_axis_and_keeps_covering_with_the_rest() -> None:
    cfg = parse_config(good_config(drone={"id": 1, "free": ["x", "y", "z", "pan", "tilt"]}), "d.toml")
    core = ControlCore(cfg, CameraSpec(), frozenset({"x", "y", "z", "yaw", "pan", "tilt"}), cfg.limits)
    core.set_map(parse_operator_map(MAP, cfg.geofence, ORIGIN))
    rb = ReadBack(0.0, 10.0, 40.0, 0, 0, 0, 0.0, 0.0, 0.0, 8.0)  # over the density's edge; the gimbal never moves
    core.reset_targets(rb)
    newly: list[str] = []
    for _ in range(40):
        out = core.step(rb, [], 0.1)
        newly += out.newly_stuck
    assert newly and set(newly) <= {"pan", "tilt"} and core.stuck == frozenset(newly)
    assert core.free == frozenset({"x", "y", "z", "pan", "tilt"}) - core.stuck
    out = core.step(rb, [], 0.1)
    rates = out.command.rates()
    assert all(rates[k] == 0.0 for k, n in ((4, "pan"), (5, "tilt")) if n in core.stuck)
    assert math.hypot(rates[0], rates[1]) > 0.1  # still flying towards the density


class _Sink:
    def __init__(self) -> None:
        self.got: list[tuple[float, bytes]] = []

    def put(self, data: bytes) -> None:
        self.got.append((time.monotonic(), data))


def test_lossy_publisher_drops_its_share_and_delays_the_rest_in_order() -> None:
    sink = _Sink()
    lossy = LossyPublisher(sink, 30.0, 0.0, seed=1)
    for k in range(2000):
        lossy.put(bytes([k % 256]))
    assert 0.25 < lossy.dropped / 2000 < 0.35 and len(sink.got) == 2000 - lossy.dropped
    late = _Sink()
    lossy = LossyPublisher(late, 0.0, 0.2)
    sent = time.monotonic()
    for k in range(5):
        lossy.put(bytes([k]))
    deadline = time.monotonic() + 5.0
    while len(late.got) < 5 and time.monotonic() < deadline:
        time.sleep(0.02)
    lossy.close()
    assert [d for _, d in late.got] == [bytes([k]) for k in range(5)]
    assert min(t for t, _ in late.got) - sent >= 0.19


def test_the_sim_config_keys_for_mesh_faults_are_checked() -> None:
    from companion.node.config import ConfigError

    cfg = parse_config(good_config(sim={"mesh_loss_pct": 20.0, "mesh_latency_ms": 100.0}), "d.toml")
    assert (cfg.mesh_loss_pct, cfg.mesh_latency_ms) == (20.0, 100.0)
    with pytest.raises(ConfigError, match=r"sim\.mesh_loss_pct"):
        parse_config(good_config(sim={"mesh_loss_pct": 120.0}), "d.toml")


@pytest.mark.parametrize(("act", "level"), [(5, "ok"), (3, "ok"), (0, "warn"), (6, "refuse"), (7, "refuse")])
def test_px4_offboard_loss_action_hold_is_asked_for_and_motors_off_refused(act: int, level: str) -> None:
    from companion.vehicle.failsafe import check_px4

    r = check_px4({"COM_OF_LOSS_T": 1.0, "COM_OBL_RC_ACT": float(act), "GF_ACTION": 2.0, "GF_MAX_HOR_DIST": 500.0})
    f = next(f for f in r.findings if f.param == "COM_OBL_RC_ACT")
    assert f.level == level, f
    assert ("COM_OBL_RC_ACT = 5" in f.text) == (level != "ok")


def test_a_stagger_waiting_for_its_handover_holds_instead_of_crashing(tmp_path: Path) -> None:
    link = FakeLink()
    app = _app(tmp_path, link)
    app.state, app._stagger = FlightState.STAGGERING, (25.0, "land")
    link.values["z_m"] = 24.5  # reached: the handover is queued, the action worker has not run it yet
    for k in range(3):
        app._tick(100.1 + 0.1 * k, 0.1)
    assert app._actions.get_nowait() == ("handover", "land")
    assert link.commands == [(0.0, 0.0, 0.0, 0.0)] * 3
