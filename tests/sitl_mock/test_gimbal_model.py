"""The gimbal model (``sitl_mock.gimbal_model``): rate limit and yaw lock."""

from __future__ import annotations

import math

import pytest

from sitl_mock.config import GimbalConfig
from sitl_mock.geometry import (
    euler_zyx_from_quat,
)
from sitl_mock.gimbal_model import GimbalModel


def test_gimbal_rate_limit_and_yaw_lock() -> None:
    g = GimbalModel(GimbalConfig(max_rate_deg_s=30.0), roll_forced_zero=False)
    g.primary = (1, 1)
    g.set_pitch_yaw(math.radians(-30), 0.0, math.nan, math.nan, flags=0, both_required=False)
    g.step(1.0, vehicle_yaw=0.0)
    assert math.degrees(g.pitch) == pytest.approx(-60.0)  # 30 deg/s
    for _ in range(10):
        g.step(0.1, 0.0)
    assert math.degrees(g.pitch) == pytest.approx(-30.0)
    # yaw lock (earth frame): 0 deg north while the vehicle faces east -> joint yaw -90
    g.set_pitch_yaw(math.radians(-30), 0.0, math.nan, math.nan, flags=16, both_required=False)
    for _ in range(50):
        g.step(0.1, vehicle_yaw=math.pi / 2)
    assert math.degrees(g.yaw) == pytest.approx(-90.0, abs=1e-6)
    qe = g.q_earth(math.pi / 2)
    assert euler_zyx_from_quat(qe)[2] == pytest.approx(0.0, abs=1e-9)
