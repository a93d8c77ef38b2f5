"""Fakes of what ``CompanionApp._tick`` uses (the vehicle link, the mesh node) and an app over them, covering
an operator map in the test process (no process, no socket)."""

from __future__ import annotations

import math
import time
from pathlib import Path
from types import SimpleNamespace
from typing import Any

from companion.coverage.camera import CameraSpec
from companion.node.app import CompanionApp
from companion.node.clock import VirtualClock
from companion.node.config import parse_config
from companion.node.states import FlightState
from companion.node.tick import ControlCore, parse_operator_map
from companion.record.format import RecordWriter, read_records
from tests.node.helpers import good_config

ORIGIN = (47.397742, 8.545594, 488.0)


MAP = SimpleNamespace(version=(1, 1), region=((-200.0, -200.0), (200.0, -200.0), (200.0, 200.0), (-200.0, 200.0)),
                      density={"gaussian": [{"weight": 1.0, "center": [20.0, 40.0], "scale": [20.0, 40.0]}]},
                      baseline=1000.0, gsd_cm=None, aoi_threshold=math.exp(-1), target_coverage=0.95)


GOOD = {"x_m": 0.0, "y_m": 10.0, "z_m": 40.0, "vx_m_s": 0.0, "vy_m_s": 0.0, "vz_m_s": 0.0, "heading_rad": 0.0,
        "relative_alt_m": 40.0, "home_known": True}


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
        self.tick_periods: list[float] = []  # VehicleLink.set_tick_period calls

    def state(self) -> SimpleNamespace:
        at = time.monotonic() - self.position_age_s  # received and decoded at once (a stamped UDP link)
        return SimpleNamespace(**self.values, position_time_s=at, position_rx_s=at)

    def health(self) -> SimpleNamespace:
        return SimpleNamespace(connected=self.connected, heartbeat_age_s=0.1)

    def report_healthy(self) -> None:
        pass

    def settle(self) -> bool:
        return True

    def set_tick_period(self, seconds: float) -> None:
        self.tick_periods.append(seconds)

    def set_velocity(self, vx: float, vy: float, vz: float, yaw_rate: float, validity_s: float = 0.5,
                     send_now: bool = False) -> None:
        self.commands.append((vx, vy, vz, yaw_rate))
        self.validities.append(validity_s)
        self.sent_now += int(send_now)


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


def make_app(tmp_path: Path, link: FakeLink) -> CompanionApp:
    cfg = parse_config(good_config(drone={"id": 1, "free": ["x", "y", "z"]}), "d.toml")
    app = CompanionApp(cfg, clock=VirtualClock(100.0))
    app.link, app.node = link, FakeNode()
    app.core = ControlCore(cfg, CameraSpec(), frozenset({"x", "y", "z", "yaw"}), cfg.limits)
    app.core.set_map(parse_operator_map(MAP, cfg.geofence, ORIGIN))
    app.record = RecordWriter(tmp_path / "rec.jsonl")
    app.state, app.paused_reason = FlightState.COVERING, None
    return app


def paused_details(tmp_path: Path, app: CompanionApp) -> list[str]:
    assert app.record is not None
    app.record.close()
    return [r["detail"] for r in read_records(tmp_path / "rec.jsonl") if r.get("event") == "paused"]
