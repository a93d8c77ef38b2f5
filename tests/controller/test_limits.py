"""Limits: saturation, box limits, geofence, and that variables not free stay fixed."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from shapely.geometry import box

from companion.coverage.config import Limits
from companion.coverage.controller import controller_step
from companion.coverage.limits import box_limited_rate, limit_to_geofence, saturate_rates
from tests.controller.helpers import ALL, config, state


def test_saturation_keeps_signs_and_horizontal_direction() -> None:
    limits = Limits()
    rates = np.array([30.0, 40.0, -9.0, 3.0, -3.0, 0.1, 50.0])
    out, active = saturate_rates(rates, limits)
    assert math.hypot(out[0], out[1]) == pytest.approx(limits.max_speed_m_s)
    assert out[1] / out[0] == pytest.approx(40.0 / 30.0)
    assert out[2] == -limits.max_climb_m_s and out[3] == limits.max_yaw_rate_rad_s
    assert out[4] == -limits.max_gimbal_rate_rad_s and out[5] == 0.1 and out[6] == limits.max_zoom_rate_mm_s
    assert active == {"max_speed", "max_climb", "max_yaw_rate", "max_gimbal_rate", "max_zoom_rate"}


@pytest.mark.parametrize(("value", "rate"), [(119.9, 5.0), (5.05, -5.0), (60.0, 1.0), (130.0, 0.0), (2.0, -1.0)])
def test_box_limit_keeps_the_next_state_in_band(value: float, rate: float) -> None:
    lo, hi, dt = 5.0, 120.0, 0.1
    limited, _ = box_limited_rate(value, rate, (lo, hi), dt)
    nxt = value + limited * dt
    if lo <= value <= hi:
        assert lo - 1e-9 <= nxt <= hi + 1e-9
    else:
        assert abs(nxt - np.clip(value, lo, hi)) < abs(value - np.clip(value, lo, hi))  # heads back in


def test_altitude_band_stops_the_climb_at_the_ceiling() -> None:
    # with the paper's Y the gradient always says "climb"
    cfg = config(free=frozenset({"x", "y", "z"}), altitude_m=(5.0, 60.0))
    chi = state(0, 20, 59.0).as_vector()
    for _ in range(20):
        cmd = controller_step(type(state()).from_vector(chi), [], cfg, 0.1)
        chi = chi + cmd.rates() * 0.1
        assert chi[2] <= 60.0 + 1e-9
    assert chi[2] == pytest.approx(60.0)
    assert "z_range" in cmd.diagnostics.active_limits


def test_not_free_variables_stay_fixed_and_gimbal_and_focal_ranges_hold() -> None:
    cfg = config(free=frozenset({"x", "y"}))
    cmd = controller_step(state(30, -40, 45, yaw_deg=20, pan_deg=10), [], cfg, 0.1)
    assert cmd.velocity_enu_m_s[2] == 0.0
    assert cmd.yaw_rate_rad_s == cmd.pan_rate_rad_s == cmd.tilt_rate_rad_s == cmd.focal_rate_mm_s == 0.0
    assert cmd.velocity_enu_m_s[:2] != (0.0, 0.0)
    cfg = config(free=ALL, pan_rad=(-0.2, 0.2), tilt_rad=(-0.2, 0.2), focal_mm=(7.9, 8.1))
    chi = state(-30, -30, 40, pan_deg=11.0, tilt_deg=-11.0).as_vector()
    for _ in range(30):
        chi = chi + controller_step(type(state()).from_vector(chi), [], cfg, 0.1).rates() * 0.1
        assert abs(chi[5]) <= 0.2 + 1e-9 and 7.9 - 1e-9 <= chi[6] <= 8.1 + 1e-9
    assert abs(chi[4]) <= 0.2 + 1e-9  # pan started outside its range and was brought back


def test_geofence_never_lets_the_end_of_the_horizon_leave() -> None:
    fence = box(-50, -50, 50, 50)
    for p, v in [((45.0, 0.0), (20.0, 5.0)), ((49.9, 49.9), (3.0, 3.0)), ((0.0, 0.0), (1.0, 1.0))]:
        out, _ = limit_to_geofence(np.array(p), np.array(v), fence, 0.6)
        assert shapely.contains_xy(fence, p[0] + out[0] * 0.6, p[1] + out[1] * 0.6)
    out, changed = limit_to_geofence(np.array([60.0, 0.0]), np.array([5.0, 0.0]), fence, 0.6)
    assert changed and out[0] < 0  # outside: back towards the fence


def test_controller_keeps_a_drone_inside_a_tight_geofence() -> None:
    """The density (centred at x = 0 and 50) pulls the drone east; the fence stops it at x = −5."""
    from dataclasses import replace

    cfg = replace(config(free=frozenset({"x", "y"})), geofence=box(-100, -100, -5, 100))
    chi = state(-20, 20, 40).as_vector()
    for _ in range(60):
        cmd = controller_step(type(state()).from_vector(chi), [], cfg, 0.1)
        chi = chi + cmd.rates() * 0.1
        assert shapely.contains_xy(cfg.geofence, chi[0], chi[1])
    assert chi[0] > -6.0  # it did go as far as it could
