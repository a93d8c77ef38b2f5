"""The vehicle model's geometry (``sitl_mock.geometry``): ENU/geodetic against pymap3d, Euler and gimbal-joint
round trips, the nadir convention."""

from __future__ import annotations

import math

import numpy as np
import pymap3d
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sitl_mock.geometry import (
    LocalTangentPlane,
    euler_zyx_from_quat,
    joints_zxy_from_quat,
    quat_from_euler_zyx,
    quat_from_joints_zxy,
    quat_rotate,
)

angles = st.floats(-3.0, 3.0)


@given(st.floats(-80, 80), st.floats(-179, 179), st.floats(-2000, 2000), st.floats(-2000, 2000),
       st.floats(-100, 500))
@settings(max_examples=50, deadline=None)
def test_enu_geodetic_matches_pymap3d(lat: float, lon: float, e: float, n: float, u: float) -> None:
    ltp = LocalTangentPlane(lat, lon, 400.0)
    ours = ltp.enu_to_geodetic(e, n, u)
    ref = pymap3d.enu2geodetic(e, n, u, lat, lon, 400.0)
    assert ours[0] == pytest.approx(ref[0], abs=1e-9)
    assert ours[1] == pytest.approx(ref[1], abs=1e-9)
    assert ours[2] == pytest.approx(ref[2], abs=1e-4)
    back = ltp.geodetic_to_enu(*ours)
    assert np.allclose(back, (e, n, u), atol=1e-4)


@given(angles, st.floats(-1.5, 1.5), angles)
@settings(max_examples=50, deadline=None)
def test_euler_zyx_roundtrip(roll: float, pitch: float, yaw: float) -> None:
    q = quat_from_euler_zyx(roll, pitch, yaw)
    r, p, y = euler_zyx_from_quat(q)
    q2 = quat_from_euler_zyx(r, p, y)
    assert abs(abs(np.dot(q, q2)) - 1.0) < 1e-9


@given(angles, st.floats(-1.5, 1.5), angles)
@settings(max_examples=50, deadline=None)
def test_gimbal_joints_roundtrip(yaw: float, roll: float, pitch: float) -> None:
    q = quat_from_joints_zxy(yaw, roll, pitch)
    q2 = quat_from_joints_zxy(*joints_zxy_from_quat(q))
    assert abs(abs(np.dot(q, q2)) - 1.0) < 1e-9


def test_nadir_convention() -> None:
    """MAVLink: gimbal pitch -90 deg looks straight down, image top (-z of the camera) towards the nose."""
    q = quat_from_euler_zyx(0.0, math.radians(-90), 0.0)
    assert np.allclose(quat_rotate(q, (1, 0, 0)), (0, 0, 1), atol=1e-12)  # optical axis: down
    assert np.allclose(quat_rotate(q, (0, 1, 0)), (0, 1, 0), atol=1e-12)  # image right: east (vehicle right)
    assert np.allclose(quat_rotate(q, (0, 0, -1)), (1, 0, 0), atol=1e-12)  # image top: north (nose)
