"""The invariants ``ptzcov sim`` checks on every sample of the vehicles' truth: a compliant flight gives no
violation, and each kind of breach (speed, climb rate, yaw rate, setpoint gap, geofence, altitude band,
separation) is reported with the drone, the time and the worst value."""

from __future__ import annotations

import math
from typing import Any

import pytest

from companion.coverage.scenario import Scenario
from companion.sim.monitor import Monitor

NADIR_Q = [math.cos(-math.pi / 4), 0.0, math.sin(-math.pi / 4), 0.0]  # pitch -90°: looking down


def _truth(t: float, x: float, y: float, z: float = 40.0, **kw: Any) -> dict[str, Any]:
    d: dict[str, Any] = {"t": t, "x": x, "y": y, "z": z, "vx": 0.0, "vy": 0.0, "vz": 0.0, "yaw_rad": 0.0,
                         "gimbal_q_vehicle": NADIR_Q, "focal_mm": 8.0, "landed": False, "behaviour": "offboard",
                         "setpoint_age_s": 0.05}
    d.update(kw)
    return d


def _run(samples: list[dict[int, dict[str, Any]]], scenario: str = "paper-case-4") -> dict[str, Any]:
    sc = Scenario.load(scenario)
    m = Monitor(sc)
    for k, truths in enumerate(samples):
        m.sample(0.2 * k, truths, {i: True for i in m.ids})
    return {v.kind: v for v in m.result.violations.values()}


def _swarm(t: float, **drone1: Any) -> dict[int, dict[str, Any]]:
    """Paper case 4's four drones 50 m apart (more than r = 30); drone 1 gets ``drone1``."""
    out = {i: _truth(t, 50.0 * (i - 1), 0.0) for i in (1, 2, 3, 4)}
    out[1].update(drone1)
    return out


def test_a_compliant_flight_has_no_violation() -> None:
    lim = Scenario.load("paper-case-4").drones[0].limits
    samples = [_swarm(0.2 * k, vx=lim.max_speed_m_s, vz=lim.max_climb_m_s, yaw_rad=0.2 * k * lim.max_yaw_rate_rad_s)
               for k in range(20)]
    assert _run(samples) == {}


@pytest.mark.parametrize(
    ("drone1", "kind", "worst"),
    [
        ({"vx": 9.0, "vy": 9.0}, "speed_over_limit", math.hypot(9.0, 9.0)),
        ({"vz": -6.0}, "climb_rate_over_limit", 6.0),
        ({"setpoint_age_s": 0.9}, "setpoint_gap_over_0.5s", 0.9),
        ({"x": 500.0}, "outside_geofence", None),
        ({"z": 300.0}, "outside_altitude_band", 300.0),
        ({"x": 40.0}, "separation_horizontal_below_r", 10.0),
    ],
)
def test_each_breach_is_reported(drone1: dict[str, Any], kind: str, worst: float | None) -> None:
    samples = [_swarm(0.0)] + [_swarm(0.2 * k, **drone1) for k in range(1, 4)]
    found = _run(samples)
    assert kind in found, found
    v = found[kind]
    assert v.drones[0] == 1 and v.ticks == 3
    if worst is not None:
        assert v.worst == pytest.approx(worst)


def test_yaw_rate_is_measured_between_samples() -> None:
    lim = Scenario.load("paper-case-4").drones[0].limits
    fast = 3.0 * lim.max_yaw_rate_rad_s
    samples = [_swarm(0.2 * k, yaw_rad=math.remainder(0.2 * k * fast, math.tau)) for k in range(10)]
    found = _run(samples)
    assert set(found) == {"yaw_rate_over_limit"}, found
    assert found["yaw_rate_over_limit"].worst == pytest.approx(fast, rel=1e-6)


def test_rates_are_not_checked_while_the_autopilot_flies() -> None:
    samples = [_swarm(0.2 * k, vx=12.0, behaviour="auto") for k in range(5)]  # e.g. RTL at cruise speed
    assert _run(samples) == {}
