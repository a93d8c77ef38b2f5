"""The paper's (yaw, pan, tilt) <-> vehicle heading + MAVLink gimbal quaternion, both ways.

Frames (docs/architecture.md "Frames and units", docs/errata.md C4 "What the angles mean on a drone"):

* Paper camera frame: R_i = R_tilt(t) R_pan(p) R_yaw(ψ) R_flip maps swarm ENU to the camera frame; camera +z
  is the optical axis, +x the image's right, +y the image's bottom (``companion.coverage.camera.rotation``).
* MAVLink gimbal frame: FRD, x along the optical axis, y to the image's right, z to the image's bottom.
  A quaternion (w, x, y, z) rotates gimbal-frame vectors into NED. In yaw-follow ("vehicle frame") the
  quaternion is relative to the vehicle's *heading frame* (roll/pitch against the horizon, yaw against the
  nose): ``R_ned = Rz(heading) R(q)``. So camera = P · gimbal with P taking (x_g, y_g, z_g) to
  (z_c, x_c, y_c), and with T the ENU <-> NED swap: ``R_i = P R_nedᵀ T``.

Consequences: ψ is the vehicle heading (clockwise from north); the gimbal quaternion depends on pan and
tilt only; pan 0 / tilt 0 is pitch −90° (nadir, image top toward the nose); pan is pitch −90° + pan (view
forward); tilt swings the view to the vehicle's right, which near nadir needs the roll axis (pure tilt =
roll −tilt). Pan and tilt together also use the yaw joint, so a pan/tilt gimbal's quaternion is streamed
(GIMBAL_MANAGER_SET_ATTITUDE, yaw-follow), never Euler pitch/yaw.

Limits: GIMBAL_MANAGER_INFORMATION's roll/pitch/yaw limits are taken as the joint limits of a yaw-roll-pitch
gimbal (outer yaw, then roll, inner pitch: ``R(q) = Rz(yaw) Rx(roll) Ry(pitch)``), which is how such
gimbals are built. ``GimbalLimits.clamp(pan, tilt)`` returns the nearest pan/tilt (along the ray to nadir)
whose joints are inside them. A gimbal without a roll axis holds tilt at 0 (``drivable_variables`` says
so); ArduPilot forces roll to 0 anyway.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from companion.coverage.camera import R_FLIP, rotation

FloatArray = NDArray[np.float64]
Quat = tuple[float, float, float, float]

#: ENU <-> NED (its own inverse).
T_ENU_NED: FloatArray = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
#: gimbal (FRD, x optical) -> paper camera (x right, y down, z optical).
P_GIMBAL_TO_CAMERA: FloatArray = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])

#: Beyond this the view is at or above the horizon: pan and tilt are capped here whatever the gimbal allows.
MAX_VIEW_ANGLE_RAD = math.radians(85.0)
#: A gimbal without roll axis is commanded at least this far from exact nadir (0.06°, 4 cm at 40 m): at
#: pitch −90° Euler yaw and roll are the same axis, and a receiver that decodes the quaternion to Euler
#: angles and drops roll (ArduPilot) may then turn the image by an arbitrary angle.
NADIR_OFFSET_RAD = 1e-3


def rot_z(a: float) -> FloatArray:
    """Rotation about z (yaw, clockwise seen from above in NED)."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rot_x(a: float) -> FloatArray:
    """Rotation about x."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a: float) -> FloatArray:
    """Rotation about y (pitch, positive nose up)."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def quat_to_matrix(q: Quat) -> FloatArray:
    """Rotation matrix of a quaternion (w, x, y, z); normalised first."""
    w, x, y, z = q
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if not (n > 0 and math.isfinite(n)):
        raise ValueError(f"not a rotation quaternion: {q!r}")
    w, x, y, z = w / n, x / n, y / n, z / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def matrix_to_quat(m: FloatArray) -> Quat:
    """Quaternion (w, x, y, z), w >= 0, of a rotation matrix (Shepperd's method)."""
    tr = float(m[0, 0] + m[1, 1] + m[2, 2])
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        w, x, y, z = 0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2]) * 2
        w, x, y, z = (m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s
    elif m[1, 1] > m[2, 2]:
        s = math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2]) * 2
        w, x, y, z = (m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s
    else:
        s = math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1]) * 2
        w, x, y, z = (m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s
    if w < 0:
        w, x, y, z = -w, -x, -y, -z
    # Exact zeros instead of 1e-17 noise: receivers that decode Euler angles near nadir are sensitive to it.
    return tuple(0.0 if abs(c) < 1e-12 else float(c) for c in (w, x, y, z))  # type: ignore[return-value]


def gimbal_ned_matrix(heading_rad: float, q: Quat, yaw_in_earth_frame: bool = False) -> FloatArray:
    """Gimbal -> NED rotation from a reported quaternion: vehicle frame (yaw-follow) or earth frame."""
    r = quat_to_matrix(q)
    return r if yaw_in_earth_frame else rot_z(heading_rad) @ r


def paper_rotation_from_gimbal(r_ned_gimbal: FloatArray) -> FloatArray:
    """R_i (swarm ENU -> paper camera) from the gimbal -> NED rotation."""
    return P_GIMBAL_TO_CAMERA @ r_ned_gimbal.T @ T_ENU_NED


def paper_angles_from_rotation(r_i: FloatArray) -> tuple[float, float, float]:
    """(yaw ψ, pan, tilt) in rad with R_i = R_tilt R_pan R_yaw R_flip; ψ in (−π, π]."""
    m = r_i @ R_FLIP  # = R_tilt R_pan R_yaw
    pan = math.asin(max(-1.0, min(1.0, float(m[1, 2]))))
    yaw = math.atan2(-float(m[1, 0]), float(m[1, 1]))
    c, s = math.cos(yaw), math.sin(yaw)
    r_yaw_t = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])  # R_yaw(ψ)ᵀ
    cp, sp = math.cos(pan), math.sin(pan)
    r_pan_t = np.array([[1.0, 0.0, 0.0], [0.0, cp, -sp], [0.0, sp, cp]])  # R_pan(p)ᵀ
    rt = m @ r_yaw_t @ r_pan_t
    tilt = math.atan2(-float(rt[0, 2]), float(rt[0, 0]))
    return yaw, pan, tilt


def gimbal_quaternion(pan_rad: float, tilt_rad: float) -> Quat:
    """The yaw-follow (vehicle frame) quaternion that gives paper pan/tilt at any heading."""
    # R(q) = Rz(ψ)ᵀ T R_iᵀ P, and it does not depend on ψ: evaluate at ψ = 0.
    r_i = rotation(0.0, pan_rad, tilt_rad)
    return matrix_to_quat(T_ENU_NED @ r_i.T @ P_GIMBAL_TO_CAMERA)


def paper_angles(heading_rad: float, q: Quat, yaw_in_earth_frame: bool = False) -> tuple[float, float, float]:
    """Read-back: (yaw ψ, pan, tilt) in rad from the vehicle heading and a GIMBAL_DEVICE_ATTITUDE_STATUS q."""
    return paper_angles_from_rotation(paper_rotation_from_gimbal(gimbal_ned_matrix(heading_rad, q, yaw_in_earth_frame)))


def joints_from_quaternion(q: Quat) -> tuple[float, float, float]:
    """(yaw, roll, pitch) joints in rad of a yaw-roll-pitch gimbal: R(q) = Rz(yaw) Rx(roll) Ry(pitch)."""
    m = quat_to_matrix(q)
    roll = math.asin(max(-1.0, min(1.0, float(m[2, 1]))))
    yaw = math.atan2(-float(m[0, 1]), float(m[1, 1]))
    pitch = math.atan2(-float(m[2, 0]), float(m[2, 2]))
    return yaw, roll, pitch


def quaternion_from_joints(yaw_rad: float, roll_rad: float, pitch_rad: float) -> Quat:
    """Inverse of ``joints_from_quaternion``."""
    return matrix_to_quat(rot_z(yaw_rad) @ rot_x(roll_rad) @ rot_y(pitch_rad))


@dataclass(frozen=True)
class GimbalLimits:
    """Joint limits (rad) and axes of the gimbal, from GIMBAL_MANAGER_INFORMATION."""

    has_roll: bool = True
    has_pitch: bool = True
    has_yaw: bool = True
    roll_min_rad: float = -math.pi / 4
    roll_max_rad: float = math.pi / 4
    pitch_min_rad: float = -math.pi / 2
    pitch_max_rad: float = math.radians(30.0)
    yaw_min_rad: float = -math.pi
    yaw_max_rad: float = math.pi

    @property
    def drivable_variables(self) -> frozenset[str]:
        """The paper's variables this gimbal (with the vehicle) can drive, from {yaw, pan, tilt, focal}.

        Yaw is the vehicle heading and focal the camera's zoom, so they are always listed; the camera
        client removes "focal" when the camera cannot zoom.
        """
        names = {"yaw", "focal"}
        if self.has_pitch:
            names.add("pan")
        if self.has_roll and self.has_pitch:
            names.add("tilt")
        return frozenset(names)

    @property
    def pan_range_rad(self) -> tuple[float, float]:
        """Pan interval from the pitch limits (pitch = −90° + pan), capped at ±MAX_VIEW_ANGLE_RAD."""
        if not self.has_pitch:
            return (0.0, 0.0)
        lo = max(self.pitch_min_rad + math.pi / 2, -MAX_VIEW_ANGLE_RAD)
        hi = min(self.pitch_max_rad + math.pi / 2, MAX_VIEW_ANGLE_RAD)
        return (min(lo, 0.0), max(hi, 0.0))

    @property
    def tilt_range_rad(self) -> tuple[float, float]:
        """Tilt interval from the roll limits (pure tilt = roll −tilt), 0 without a roll axis."""
        if "tilt" not in self.drivable_variables:
            return (0.0, 0.0)
        lo = max(-self.roll_max_rad, -MAX_VIEW_ANGLE_RAD)
        hi = min(-self.roll_min_rad, MAX_VIEW_ANGLE_RAD)
        return (min(lo, 0.0), max(hi, 0.0))

    def joints_within(self, yaw: float, roll: float, pitch: float, tol_rad: float = 1e-9) -> bool:
        """Joint angles inside the limits (a missing axis must stay at its neutral angle)."""
        roll_lo, roll_hi = (self.roll_min_rad, self.roll_max_rad) if self.has_roll else (0.0, 0.0)
        yaw_lo, yaw_hi = (self.yaw_min_rad, self.yaw_max_rad) if self.has_yaw else (0.0, 0.0)
        full_yaw = self.has_yaw and self.yaw_max_rad - self.yaw_min_rad >= 2 * math.pi - 1e-6
        ok_yaw = full_yaw or yaw_lo - tol_rad <= yaw <= yaw_hi + tol_rad
        return (
            ok_yaw
            and roll_lo - tol_rad <= roll <= roll_hi + tol_rad
            and self.pitch_min_rad - tol_rad <= pitch <= self.pitch_max_rad + tol_rad
        )

    def reachable(self, pan_rad: float, tilt_rad: float) -> bool:
        """The gimbal can hold this pan/tilt."""
        return self.joints_within(*joints_from_quaternion(gimbal_quaternion(pan_rad, tilt_rad)))

    def clamp(self, pan_rad: float, tilt_rad: float) -> tuple[float, float]:
        """The nearest reachable (pan, tilt): each clamped to its range, then scaled toward nadir."""
        (plo, phi), (tlo, thi) = self.pan_range_rad, self.tilt_range_rad
        p, t = min(max(pan_rad, plo), phi), min(max(tilt_rad, tlo), thi)
        if not self.has_roll and abs(p) < NADIR_OFFSET_RAD:
            p = NADIR_OFFSET_RAD if phi >= NADIR_OFFSET_RAD else -NADIR_OFFSET_RAD
        if self.reachable(p, t):
            return p, t
        lo, hi = 0.0, 1.0  # nadir (0, 0) is reachable for any gimbal that can look down
        for _ in range(30):
            mid = 0.5 * (lo + hi)
            if self.reachable(mid * p, mid * t):
                lo = mid
            else:
                hi = mid
        return lo * p, lo * t
