"""Guidance: the velocity the flight controller asks for in each behaviour (take-off, land, return,
external setpoints, hold), and the navigation state behind it (setpoint, hold point, take-off and
return targets). The stack's own profiles (climb and landing speeds, return altitude) come from its
``Autopilot``; nothing here speaks MAVLink.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

from . import modes as M
from .airframe import POS_GAIN, STILL, VEL_TAU, Airframe, Guidance, Limits

if TYPE_CHECKING:
    from .autopilots.base import Autopilot

NAN = float("nan")


@dataclass
class Setpoint:
    """An external position/velocity target in local NED (NaN = not controlled on that axis)."""

    pos: tuple[float, float, float]
    vel: tuple[float, float, float]
    acc: tuple[float, float, float]
    yaw: float
    yaw_rate: float
    auto_yaw: bool  # ArduPilot: neither yaw nor yaw rate given -> face the direction of travel
    frame: int
    type_mask: int
    t: float
    velocity_type: bool  # subject to ArduPilot's GUID_TIMEOUT


class Navigator:
    """Where the vehicle is trying to go, and the guidance that gets it there."""

    def __init__(self, airframe: Airframe, autopilot: Autopilot) -> None:
        self.af = airframe
        self.autopilot = autopilot
        self.setpoint: Setpoint | None = None
        self.hold: tuple[float, float, float] | None = None  # NED point held in the hold behaviours
        self.takeoff_alt_m = 0.0  # above home
        self.rtl_phase = "climb"  # climb -> return -> land
        self.takeoff_reached = False  # set by guidance when a take-off reaches its altitude

    def reset(self, behaviour: str) -> None:
        """A new mode: forget the last hold point; a new return starts with its climb."""
        self.hold = None
        if behaviour == M.RTL:
            self.rtl_phase = "climb"

    def wants_climb(self) -> bool:
        """The external setpoint asks to leave the ground (auto-disarm waits for it)."""
        sp, d = self.setpoint, self.af.d
        if sp is None:
            return False
        if math.isfinite(sp.pos[2]) and sp.pos[2] < d - 0.2:
            return True
        return math.isfinite(sp.vel[2]) and sp.vel[2] < -0.1

    def hold_point(self) -> tuple[float, float, float] | None:
        """Brake first, then hold the point where the vehicle stopped."""
        if self.hold is None and self.af.speed_m_s() < 0.3:
            self.hold = (self.af.n, self.af.e, self.af.d)
        return self.hold

    def guidance(self, behaviour: str, limits: Limits) -> Guidance:
        """The velocity command NED, yaw target, yaw-rate target and auto-yaw for ``behaviour``."""
        if behaviour == M.TAKEOFF:
            return self._takeoff(limits)
        if behaviour == M.LAND:
            lp = self.hold_point()
            if lp is None:
                return STILL
            af = self.af
            return Guidance(POS_GAIN * (lp[0] - af.n), POS_GAIN * (lp[1] - af.e),
                            self.autopilot.land_descent_m_s(af.height_m, limits.descent_m_s))
        if behaviour == M.RTL:
            return self._rtl(limits)
        if behaviour == M.OFFBOARD and self.setpoint is not None:
            return self._follow(self.setpoint)
        # hold (and offboard/guided without a setpoint): brake, then hold position
        h = self.hold_point()
        if h is None:
            return STILL
        af = self.af
        return Guidance(POS_GAIN * (h[0] - af.n), POS_GAIN * (h[1] - af.e), POS_GAIN * (h[2] - af.d))

    def _takeoff(self, limits: Limits) -> Guidance:
        af = self.af
        speed = self.autopilot.takeoff_climb_m_s(af.height_m, limits.climb_m_s)
        err = -self.takeoff_alt_m - af.d
        vd = max(-speed, min(limits.descent_m_s, POS_GAIN * err))
        hp = self.hold or (af.n, af.e, af.d)
        self.hold = (hp[0], hp[1], -self.takeoff_alt_m)
        if abs(err) < 0.1:
            self.takeoff_reached = True
        return Guidance(POS_GAIN * (hp[0] - af.n), POS_GAIN * (hp[1] - af.e), vd)

    def _rtl(self, limits: Limits) -> Guidance:
        af = self.af
        ap = self.autopilot
        if self.rtl_phase == "climb":
            target_d = min(af.d, -ap.rtl_altitude_m())
            if af.d <= target_d + 0.3:
                self.rtl_phase = "return"
            hp = self.hold_point() or (af.n, af.e, af.d)
            return Guidance(POS_GAIN * (hp[0] - af.n), POS_GAIN * (hp[1] - af.e), POS_GAIN * (target_d - af.d))
        dist = math.hypot(af.n, af.e)
        if self.rtl_phase == "return":
            if dist < 0.5:
                self.rtl_phase = "land"
                self.hold = (0.0, 0.0, af.d)
            cruise = ap.rtl_cruise_m_s(limits.xy_speed_m_s)
            k = min(1.0, cruise / max(dist * POS_GAIN, 1e-9))
            yaw_t = math.atan2(-af.e, -af.n) if dist > 2.0 else None
            return Guidance(-af.n * POS_GAIN * k, -af.e * POS_GAIN * k, 0.0, yaw_t, None if yaw_t else 0.0)
        return Guidance(-POS_GAIN * af.n, -POS_GAIN * af.e, ap.land_descent_m_s(af.height_m, limits.descent_m_s))

    def _follow(self, sp: Setpoint) -> Guidance:
        af = self.af
        here = (af.n, af.e, af.d)
        speed = (af.vn, af.ve, af.vd)
        v = []
        for i in range(3):
            pos, vel = sp.pos[i], sp.vel[i]
            if math.isfinite(pos):
                cmd = POS_GAIN * (pos - here[i]) + (vel if math.isfinite(vel) else 0.0)
            elif math.isfinite(vel):
                cmd = vel
            elif math.isfinite(sp.acc[i]):
                cmd = speed[i] + sp.acc[i] * VEL_TAU
            else:
                hold = self.hold or here
                self.hold = hold
                cmd = POS_GAIN * (hold[i] - here[i])
            v.append(cmd)
        return Guidance(v[0], v[1], v[2], sp.yaw if math.isfinite(sp.yaw) else None,
                        sp.yaw_rate if math.isfinite(sp.yaw_rate) else None, sp.auto_yaw)
