"""Rotations and geodesy for the vehicle model: small, dependency-free and fast (called per message).

Conventions (MAVLink's): quaternions are ``(w, x, y, z)`` and rotate a vector from the body/camera frame
into the earth frame (NED); Euler angles are aerospace ZYX (yaw, then pitch, then roll), pitch positive up
(nose up), yaw clockwise from north.
"""

from __future__ import annotations

import math

Quat = tuple[float, float, float, float]
Vec3 = tuple[float, float, float]

# WGS-84
_A = 6378137.0
_F = 1.0 / 298.257223563
_E2 = _F * (2.0 - _F)
_B = _A * (1.0 - _F)
_EP2 = (_A * _A - _B * _B) / (_B * _B)


def wrap_pi(angle_rad: float) -> float:
    """Wrap an angle to [-pi, pi)."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


def quat_mul(a: Quat, b: Quat) -> Quat:
    """Hamilton product a*b (apply b first, then a)."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def quat_normalize(q: Quat) -> Quat:
    """Unit quaternion with non-negative w (the same rotation)."""
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    if n == 0.0 or not math.isfinite(n):
        raise ValueError("quaternion has no direction")
    s = 1.0 / n if q[0] >= 0.0 else -1.0 / n
    return (q[0] * s, q[1] * s, q[2] * s, q[3] * s)


def quat_from_axis_angle(axis: int, angle_rad: float) -> Quat:
    """Rotation about body axis 0 (x), 1 (y) or 2 (z)."""
    h = 0.5 * angle_rad
    c, s = math.cos(h), math.sin(h)
    if axis == 0:
        return (c, s, 0.0, 0.0)
    if axis == 1:
        return (c, 0.0, s, 0.0)
    return (c, 0.0, 0.0, s)


def quat_from_euler_zyx(roll_rad: float, pitch_rad: float, yaw_rad: float) -> Quat:
    """q = Rz(yaw) Ry(pitch) Rx(roll): MAVLink's Euler convention."""
    return quat_mul(
        quat_mul(quat_from_axis_angle(2, yaw_rad), quat_from_axis_angle(1, pitch_rad)),
        quat_from_axis_angle(0, roll_rad),
    )


def euler_zyx_from_quat(q: Quat) -> tuple[float, float, float]:
    """(roll, pitch, yaw) of q = Rz(yaw) Ry(pitch) Rx(roll)."""
    w, x, y, z = q
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    s = max(-1.0, min(1.0, 2.0 * (w * y - z * x)))
    pitch = math.asin(s)
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, yaw


def quat_from_joints_zxy(yaw_rad: float, roll_rad: float, pitch_rad: float) -> Quat:
    """q = Rz(yaw) Rx(roll) Ry(pitch): a yaw-roll-pitch gimbal (outer yaw motor, inner pitch motor)."""
    return quat_mul(
        quat_mul(quat_from_axis_angle(2, yaw_rad), quat_from_axis_angle(0, roll_rad)),
        quat_from_axis_angle(1, pitch_rad),
    )


def joints_zxy_from_quat(q: Quat) -> tuple[float, float, float]:
    """(yaw, roll, pitch) with q = Rz(yaw) Rx(roll) Ry(pitch); singular only at roll = +-90 deg."""
    m = quat_to_matrix(q)
    roll = math.asin(max(-1.0, min(1.0, m[2][1])))
    yaw = math.atan2(-m[0][1], m[1][1])
    pitch = math.atan2(-m[2][0], m[2][2])
    return yaw, roll, pitch


def quat_to_matrix(q: Quat) -> tuple[Vec3, Vec3, Vec3]:
    """Rotation matrix (rows) of a unit quaternion."""
    w, x, y, z = q
    return (
        (1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
        (2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
        (2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)),
    )


def quat_rotate(q: Quat, v: Vec3) -> Vec3:
    """Rotate v by q (body -> earth)."""
    m = quat_to_matrix(q)
    return (
        m[0][0] * v[0] + m[0][1] * v[1] + m[0][2] * v[2],
        m[1][0] * v[0] + m[1][1] * v[1] + m[1][2] * v[2],
        m[2][0] * v[0] + m[2][1] * v[1] + m[2][2] * v[2],
    )


def quat_angle_between(a: Quat, b: Quat) -> float:
    """Rotation angle (rad, 0..pi) between two unit quaternions."""
    d = abs(a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3])
    return 2.0 * math.acos(min(1.0, d))


class LocalTangentPlane:
    """ENU <-> geodetic about one WGS-84 origin (exact ellipsoid maths, no small-area approximation)."""

    def __init__(self, lat_deg: float, lon_deg: float, alt_m: float) -> None:
        self.lat0, self.lon0, self.alt0 = lat_deg, lon_deg, alt_m
        phi, lam = math.radians(lat_deg), math.radians(lon_deg)
        self._sp, self._cp = math.sin(phi), math.cos(phi)
        self._sl, self._cl = math.sin(lam), math.cos(lam)
        n = _A / math.sqrt(1.0 - _E2 * self._sp * self._sp)
        self._x0 = (n + alt_m) * self._cp * self._cl
        self._y0 = (n + alt_m) * self._cp * self._sl
        self._z0 = (n * (1.0 - _E2) + alt_m) * self._sp

    def enu_to_geodetic(self, e: float, n: float, u: float) -> tuple[float, float, float]:
        """(lat_deg, lon_deg, alt_m) of an ENU point."""
        sp, cp, sl, cl = self._sp, self._cp, self._sl, self._cl
        x = self._x0 - sl * e - sp * cl * n + cp * cl * u
        y = self._y0 + cl * e - sp * sl * n + cp * sl * u
        z = self._z0 + cp * n + sp * u
        return ecef_to_geodetic(x, y, z)

    def geodetic_to_enu(self, lat_deg: float, lon_deg: float, alt_m: float) -> Vec3:
        """ENU of a geodetic point."""
        phi, lam = math.radians(lat_deg), math.radians(lon_deg)
        s = math.sin(phi)
        nn = _A / math.sqrt(1.0 - _E2 * s * s)
        x = (nn + alt_m) * math.cos(phi) * math.cos(lam) - self._x0
        y = (nn + alt_m) * math.cos(phi) * math.sin(lam) - self._y0
        z = (nn * (1.0 - _E2) + alt_m) * s - self._z0
        sp, cp, sl, cl = self._sp, self._cp, self._sl, self._cl
        e = -sl * x + cl * y
        n = -sp * cl * x - sp * sl * y + cp * z
        u = cp * cl * x + cp * sl * y + sp * z
        return e, n, u


def ecef_to_geodetic(x: float, y: float, z: float) -> tuple[float, float, float]:
    """WGS-84 ECEF -> (lat_deg, lon_deg, alt_m); Bowring's method plus one refinement (sub-mm)."""
    p = math.hypot(x, y)
    lon = math.atan2(y, x)
    theta = math.atan2(z * _A, p * _B)
    st, ct = math.sin(theta), math.cos(theta)
    lat = math.atan2(z + _EP2 * _B * st**3, p - _E2 * _A * ct**3)
    for _ in range(2):
        s = math.sin(lat)
        n = _A / math.sqrt(1.0 - _E2 * s * s)
        alt = p / math.cos(lat) - n
        lat = math.atan2(z, p * (1.0 - _E2 * n / (n + alt)))
    s = math.sin(lat)
    n = _A / math.sqrt(1.0 - _E2 * s * s)
    alt = p / math.cos(lat) - n
    return math.degrees(lat), math.degrees(lon), alt
