"""The paper (yaw, pan, tilt) <-> heading + gimbal quaternion mapping."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from companion.coverage.camera import CameraSpec, CameraState, footprint_corners, optical_axis
from gimbal.mapping import (
    GimbalLimits,
    gimbal_quaternion,
    joints_from_quaternion,
    paper_angles,
    quat_to_matrix,
    quaternion_from_joints,
    rot_z,
)

angles = st.floats(min_value=-1.2, max_value=1.2)
headings = st.floats(min_value=-3.1, max_value=3.1)


def fov_corners(
    heading: float,
    q: tuple[float, float, float, float],
    hfov: float,
    vfov: float,
    x: float,
    y: float,
    z: float,
) -> np.ndarray:
    """Ground corners from a MAVLink camera attitude, written from the MAVLink conventions alone."""
    r_ned = rot_z(heading) @ quat_to_matrix(q)
    th, tv = math.tan(hfov / 2), math.tan(vfov / 2)
    out = []
    for dy, dz in ((-th, -tv), (th, -tv), (th, tv), (-th, tv)):  # image TL, TR, BR, BL (z_g = image down)
        n, e, d = r_ned @ np.array([1.0, dy, dz])
        t = z / d
        out.append((x + t * e, y + t * n))
    return np.array(out)


def test_nadir_is_pitch_minus_90_image_top_forward() -> None:
    _yaw, roll, pitch = joints_from_quaternion(gimbal_quaternion(0.0, 0.0))
    assert pitch == pytest.approx(-math.pi / 2)
    assert roll == pytest.approx(0.0, abs=1e-9)


def test_pan_is_pitch_and_moves_view_forward() -> None:
    yaw, roll, pitch = joints_from_quaternion(gimbal_quaternion(math.radians(30), 0.0))
    assert (yaw, roll, pitch) == pytest.approx((0.0, 0.0, math.radians(-60)), abs=1e-9)
    # heading east: forward view means the optical axis gains +x (east)
    axis = optical_axis(CameraState(0, 0, 40, yaw_rad=math.pi / 2, pan_rad=math.radians(30)))
    assert axis[0] > 0.4 and abs(axis[1]) < 1e-9


def test_pure_tilt_is_negative_roll() -> None:
    _yaw, roll, pitch = joints_from_quaternion(gimbal_quaternion(0.0, math.radians(20)))
    assert roll == pytest.approx(math.radians(-20))
    assert pitch == pytest.approx(-math.pi / 2)


@settings(max_examples=200, deadline=None)
@given(headings, angles, angles)
def test_round_trip(heading: float, pan: float, tilt: float) -> None:
    yaw2, pan2, tilt2 = paper_angles(heading, gimbal_quaternion(pan, tilt))
    assert math.remainder(yaw2 - heading, 2 * math.pi) == pytest.approx(0.0, abs=1e-9)
    assert (pan2, tilt2) == pytest.approx((pan, tilt), abs=1e-9)


def test_earth_frame_readback_equals_vehicle_frame() -> None:
    heading, q = 0.8, gimbal_quaternion(0.3, -0.2)
    from gimbal.mapping import matrix_to_quat

    q_earth = matrix_to_quat(rot_z(heading) @ quat_to_matrix(q))
    assert paper_angles(0.0, q_earth, yaw_in_earth_frame=True) == pytest.approx(paper_angles(heading, q))


@settings(max_examples=100, deadline=None)
@given(headings, st.floats(-0.9, 0.9), st.floats(-0.6, 0.6), st.floats(4.0, 30.0))
def test_footprint_matches_mavlink_fov_geometry(heading: float, pan: float, tilt: float, focal: float) -> None:
    spec = CameraSpec()
    state = CameraState(3.0, -2.0, 40.0, heading, pan, tilt, focal)
    ours = footprint_corners(spec, state)
    if ours is None:
        return
    hfov = 2 * math.atan(spec.sensor_width_mm / (2 * focal))  # image horizontal = camera x = L_w
    vfov = 2 * math.atan(spec.sensor_length_mm / (2 * focal))
    theirs = fov_corners(heading, gimbal_quaternion(pan, tilt), hfov, vfov, 3.0, -2.0, 40.0)
    assert np.allclose(ours, theirs, atol=1e-6)


def test_joint_round_trip() -> None:
    for y, r, p in ((0.3, -0.2, -1.2), (-2.0, 0.4, -0.3), (0.0, 0.0, -math.pi / 2)):
        assert joints_from_quaternion(quaternion_from_joints(y, r, p)) == pytest.approx((y, r, p), abs=1e-9)


def test_two_axis_gimbal_holds_tilt_and_reports_it() -> None:
    lim = GimbalLimits(has_roll=False, roll_min_rad=0.0, roll_max_rad=0.0)
    assert lim.drivable_variables == frozenset({"yaw", "pan", "focal"})
    pan, tilt = lim.clamp(0.3, 0.4)
    assert tilt == 0.0 and pan == pytest.approx(0.3)
    q = gimbal_quaternion(*lim.clamp(0.0, 0.0))  # not exactly nadir: Euler decoding stays well defined
    assert q[1] == 0.0 and q[3] == 0.0 and 0 < lim.clamp(0.0, 0.0)[0] <= 1e-3


def test_clamp_keeps_joints_inside_limits() -> None:
    lim = GimbalLimits(
        roll_min_rad=math.radians(-45),
        roll_max_rad=math.radians(45),
        pitch_min_rad=math.radians(-120),
        pitch_max_rad=math.radians(30),
    )
    assert "tilt" in lim.drivable_variables
    assert lim.clamp(0.2, 0.1) == (0.2, 0.1)  # inside: untouched
    for pan, tilt in ((-1.2, 1.2), (1.5, -1.5), (-0.6, 0.9), (0.0, 1.0)):
        p, t = lim.clamp(pan, tilt)
        _y, r, pi = joints_from_quaternion(gimbal_quaternion(p, t))
        assert math.radians(-45) - 1e-6 <= r <= math.radians(45) + 1e-6
        assert math.radians(-120) - 1e-6 <= pi <= math.radians(30) + 1e-6
        assert abs(p) <= abs(pan) and abs(t) <= abs(tilt)
    # pan below the pitch limit (−120° = pan −30°) is clamped to it
    assert lim.clamp(-0.9, 0.0)[0] == pytest.approx(math.radians(-30))
