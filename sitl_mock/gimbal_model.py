"""The gimbal device behind the gimbal manager: joints, limits, rate limits and control arbitration.

The camera attitude is kept as three joint angles of a yaw-roll-pitch gimbal (outer yaw motor, then roll,
then the inner pitch motor) relative to the vehicle's *heading frame*: roll and pitch are stabilised
against the horizon, yaw is relative to the vehicle's nose. That is exactly MAVLink's "vehicle frame" for
GIMBAL_DEVICE_ATTITUDE_STATUS (flag YAW_IN_VEHICLE_FRAME), so the reported quaternion is
``q_vehicle = Rz(yaw) Rx(roll) Ry(pitch)`` and the camera's earth-frame (NED) attitude is
``q_earth = Rz(heading) * q_vehicle``. The camera frame is FRD with x along the optical axis, so pitch
-90 deg looks straight down with the image top towards the vehicle's nose.
"""

from __future__ import annotations

import math
from typing import Any

from .config import GimbalConfig
from .geometry import (
    Quat,
    euler_zyx_from_quat,
    joints_zxy_from_quat,
    quat_from_axis_angle,
    quat_from_joints_zxy,
    quat_mul,
    quat_normalize,
    wrap_pi,
)

# MAVLink GIMBAL_MANAGER_FLAGS / GIMBAL_DEVICE_FLAGS
FLAG_ROLL_LOCK = 4
FLAG_PITCH_LOCK = 8
FLAG_YAW_LOCK = 16
FLAG_YAW_IN_VEHICLE_FRAME = 32
FLAG_YAW_IN_EARTH_FRAME = 64


def yaw_is_earth_frame(flags: int) -> bool:
    """MAVLink rule: explicit frame flags win; otherwise YAW_LOCK means earth frame (north)."""
    if flags & FLAG_YAW_IN_EARTH_FRAME:
        return True
    if flags & FLAG_YAW_IN_VEHICLE_FRAME:
        return False
    return bool(flags & FLAG_YAW_LOCK)


class GimbalModel:
    """A rate-limited gimbal with joint limits, driven by a manager that arbitrates control."""

    def __init__(self, cfg: GimbalConfig, roll_forced_zero: bool) -> None:
        self.cfg = cfg
        self.roll_forced_zero = roll_forced_zero or not cfg.has_roll
        self.yaw = 0.0
        self.roll = 0.0
        self.pitch = math.radians(cfg.initial_pitch_deg)
        self.rates = (0.0, 0.0, 0.0)  # roll, pitch, yaw joint rates (rad/s) of the last step
        self._target_q: Quat | None = quat_from_joints_zxy(0.0, 0.0, self.pitch)
        self._joints_cache: tuple[tuple[Any, ...], tuple[float, float, float]] | None = None
        self._target_earth = False
        self._rate_cmd: tuple[float, float, float] | None = None  # roll, pitch, yaw rates (rad/s)
        self.yaw_lock = False
        self.stuck = False
        self.primary: tuple[int, int] = (0, 0)
        self.secondary: tuple[int, int] = (0, 0)
        self.ignored_setpoints = 0

    # ---- limits ---------------------------------------------------------------------------------
    @property
    def yaw_full_circle(self) -> bool:
        return self.cfg.yaw_max_deg - self.cfg.yaw_min_deg >= 360.0 - 1e-6

    def _clamp(self, yaw: float, roll: float, pitch: float) -> tuple[float, float, float]:
        c = self.cfg
        if self.roll_forced_zero:
            roll = 0.0
        else:
            roll = min(max(roll, math.radians(c.roll_min_deg)), math.radians(c.roll_max_deg))
        pitch = min(max(pitch, math.radians(c.pitch_min_deg)), math.radians(c.pitch_max_deg))
        if not self.yaw_full_circle:
            yaw = min(max(wrap_pi(yaw), math.radians(c.yaw_min_deg)), math.radians(c.yaw_max_deg))
        return yaw, roll, pitch

    def _joints_of(self, q_heading: Quat) -> tuple[float, float, float]:
        if self.roll_forced_zero:
            # ArduPilot: Euler (ZYX) angles of the setpoint, roll dropped.
            _, pitch, yaw = euler_zyx_from_quat(q_heading)
            return self._clamp(yaw, 0.0, pitch)
        yaw, roll, pitch = joints_zxy_from_quat(q_heading)
        return self._clamp(yaw, roll, pitch)

    # ---- arbitration ----------------------------------------------------------------------------
    def in_control(self, sysid: int, compid: int) -> bool:
        return (sysid, compid) in (self.primary, self.secondary) and (sysid, compid) != (0, 0)

    def configure(self, sender: tuple[int, int], p1: float, p2: float, p3: float, p4: float) -> None:
        """MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE: -1 unchanged, -2 myself, -3 release if I have it."""
        self.primary = self._resolve(self.primary, sender, p1, p2)
        self.secondary = self._resolve(self.secondary, sender, p3, p4)

    @staticmethod
    def _resolve(current: tuple[int, int], sender: tuple[int, int], sysid: float,
                 compid: float) -> tuple[int, int]:
        s, c = round(sysid), round(compid)
        if s == -1:
            return current
        if s == -2:
            return sender
        if s == -3:
            return (0, 0) if current == sender else current
        if s < 0 or c < 0:
            return current
        return (s, c)

    # ---- setpoints ------------------------------------------------------------------------------
    def set_attitude(self, q: tuple[float, float, float, float], rates: tuple[float, float, float],
                     flags: int) -> None:
        """GIMBAL_MANAGER_SET_ATTITUDE: q (NaN = ignored) and/or angular rates (x, y, z; NaN = ignored)."""
        earth = yaw_is_earth_frame(flags)
        self.yaw_lock = earth
        if all(math.isfinite(v) for v in q):
            try:
                self._target_q = quat_normalize(q)
            except ValueError:
                return
            self._target_earth = earth
            self._rate_cmd = None
        elif all(math.isfinite(v) for v in rates):
            self._target_q = None
            self._rate_cmd = (rates[0], rates[1], rates[2])

    def set_pitch_yaw(self, pitch: float, yaw: float, pitch_rate: float, yaw_rate: float, flags: int,
                      both_required: bool) -> None:
        """Pitch/yaw angles (rad) or rates (rad/s), no roll. NaN means 'not set'."""
        earth = yaw_is_earth_frame(flags)
        self.yaw_lock = earth
        have_p, have_y = math.isfinite(pitch), math.isfinite(yaw)
        if both_required and not (have_p and have_y):
            have_p = have_y = False
        if have_p or have_y:
            cur_pitch = self.pitch
            cur_yaw = self.yaw
            p = pitch if have_p else cur_pitch
            y = yaw if have_y else cur_yaw
            self._target_q = quat_mul(quat_from_axis_angle(2, y), quat_from_axis_angle(1, p))
            self._target_earth = earth and have_y
            self._rate_cmd = None
        elif math.isfinite(pitch_rate) or math.isfinite(yaw_rate):
            pr = pitch_rate if math.isfinite(pitch_rate) else 0.0
            yr = yaw_rate if math.isfinite(yaw_rate) else 0.0
            self._target_q = None
            self._rate_cmd = (0.0, pr, yr)

    # ---- motion ---------------------------------------------------------------------------------
    def step(self, dt: float, vehicle_yaw: float) -> None:
        if self.stuck or dt <= 0.0:
            self.rates = (0.0, 0.0, 0.0)
            return
        max_step = math.radians(self.cfg.max_rate_deg_s) * dt
        if self._target_q is not None:
            # the joint targets change only with a new target (or, for an earth-frame one, the vehicle's
            # yaw): the companion sends at its tick rate, the model steps at 50 Hz
            key = (self._target_q, self._target_earth, vehicle_yaw if self._target_earth else 0.0)
            if self._joints_cache is None or self._joints_cache[0] != key:
                q = self._target_q
                if self._target_earth:
                    q = quat_mul(quat_from_axis_angle(2, -vehicle_yaw), q)
                self._joints_cache = (key, self._joints_of(q))
            ty, tr, tp = self._joints_cache[1]
        elif self._rate_cmd is not None:
            rr, pr, yr = self._rate_cmd
            ty, tr, tp = self._clamp(self.yaw + yr * dt, self.roll + rr * dt, self.pitch + pr * dt)
        else:
            return
        dy = wrap_pi(ty - self.yaw) if self.yaw_full_circle else ty - self.yaw
        dr, dp = tr - self.roll, tp - self.pitch
        dy, dr, dp = (max(-max_step, min(max_step, d)) for d in (dy, dr, dp))
        self.yaw = wrap_pi(self.yaw + dy) if self.yaw_full_circle else self.yaw + dy
        self.roll += dr
        self.pitch += dp
        self.rates = (dr / dt, dp / dt, dy / dt)

    def q_vehicle(self) -> Quat:
        """Attitude in MAVLink's vehicle frame (roll/pitch vs horizon, yaw vs the nose), [w, x, y, z]."""
        return quat_from_joints_zxy(self.yaw, self.roll, self.pitch)

    def q_earth(self, vehicle_yaw: float) -> Quat:
        """Attitude in the earth frame (NED), [w, x, y, z]: q_earth = Rz(heading) * q_vehicle."""
        return quat_mul(quat_from_axis_angle(2, vehicle_yaw), self.q_vehicle())
