"""The airframe's true state and its motion: a multicopter that follows a velocity command.

Both stacks fly the same airframe; what differs (limits, climb and landing profiles) comes in as
``Limits`` and ``Guidance`` from the autopilot. Nothing here knows about modes or MAVLink.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .geometry import wrap_pi

G = 9.80665  # m/s^2
POS_GAIN = 1.0  # 1/s: position error -> velocity command
VEL_TAU = 0.5  # s: first-order velocity response
YAW_GAIN = 2.0  # 1/s: yaw error -> yaw-rate command
YAW_RATE_TAU = 0.2  # s
ACC_Z_MAX = 3.0  # m/s^2
WIND_RESIDUAL = 0.1  # the flight controller rejects most of the wind; this share remains as velocity error


@dataclass(frozen=True)
class Limits:
    """The stack's speed limits for guided flight."""

    xy_speed_m_s: float
    climb_m_s: float
    descent_m_s: float
    xy_accel_m_s2: float
    yaw_rate_rad_s: float


@dataclass(frozen=True)
class Guidance:
    """What the flight controller asks of the airframe this step.

    Velocity in local NED (m/s). Yaw: an absolute target ``yaw_rad`` wins over ``yaw_rate_rad_s``; with
    neither and ``auto_yaw`` the nose turns into the direction of travel (ArduPilot's default).
    """

    vn_m_s: float
    ve_m_s: float
    vd_m_s: float
    yaw_rad: float | None = None
    yaw_rate_rad_s: float | None = 0.0
    auto_yaw: bool = False


#: stay where you are
STILL = Guidance(0.0, 0.0, 0.0)


class Airframe:
    """True kinematic state, local NED about the vehicle's own home (its spawn point).

    ``n``, ``e``, ``d`` (m), ``vn``, ``ve``, ``vd`` (m/s), ``an``, ``ae`` (m/s², the horizontal
    acceleration that tilts the airframe), ``yaw`` (rad, clockwise from north), ``yaw_rate`` (rad/s),
    ``battery`` (0..1 of capacity).
    """

    def __init__(self, yaw_rad: float, battery_capacity_s: float, wind_ne_m_s: tuple[float, float]) -> None:
        self.n = self.e = self.d = 0.0
        self.vn = self.ve = self.vd = 0.0
        self.an = self.ae = 0.0
        self.yaw = yaw_rad
        self.yaw_rate = 0.0
        self.armed = False
        self.landed = True
        self.took_off = False  # left the ground since arming
        self.battery = 1.0
        self.battery_capacity_s = battery_capacity_s
        self.wind_ne_m_s = wind_ne_m_s

    @property
    def height_m(self) -> float:
        """Height above home (m)."""
        return -self.d

    def speed_m_s(self) -> float:
        return math.hypot(math.hypot(self.vn, self.ve), self.vd)

    def step(self, dt: float, guidance: Guidance, limits: Limits) -> bool:
        """Advance by ``dt`` s; True if the airframe touched down in this step."""
        if not self.armed:
            return self._unpowered(dt)
        vn_c, ve_c, vd_c = guidance.vn_m_s, guidance.ve_m_s, guidance.vd_m_s
        h = math.hypot(vn_c, ve_c)
        if h > limits.xy_speed_m_s:
            vn_c, ve_c = vn_c * limits.xy_speed_m_s / h, ve_c * limits.xy_speed_m_s / h
        vd_c = max(-limits.climb_m_s, min(limits.descent_m_s, vd_c))
        if self.landed and vd_c >= 0.0:
            vn_c = ve_c = 0.0  # on the ground nothing moves until it climbs
        wn, we = self.wind_ne_m_s
        an = (vn_c + WIND_RESIDUAL * wn - self.vn) / VEL_TAU
        ae = (ve_c + WIND_RESIDUAL * we - self.ve) / VEL_TAU
        a = math.hypot(an, ae)
        if a > limits.xy_accel_m_s2:
            an, ae = an * limits.xy_accel_m_s2 / a, ae * limits.xy_accel_m_s2 / a
        ad = max(-ACC_Z_MAX, min(ACC_Z_MAX, (vd_c - self.vd) / VEL_TAU))
        self.vn += an * dt
        self.ve += ae * dt
        self.vd += ad * dt
        self.an, self.ae = an, ae
        self._turn(dt, guidance, limits.yaw_rate_rad_s)
        touched_down = self._integrate(dt)
        drain = 0.1 if self.landed else 1.0
        self.battery = max(0.0, self.battery - dt / self.battery_capacity_s * drain)
        return touched_down

    def _unpowered(self, dt: float) -> bool:
        if self.d < 0.0:  # motors off in the air: it falls
            self.vd = min(self.vd + G * dt, 30.0)
            self.vn *= 0.98
            self.ve *= 0.98
        else:
            self.vn = self.ve = self.vd = 0.0
        self.yaw_rate = 0.0
        self.an = self.ae = 0.0
        return self._integrate(dt)

    def _turn(self, dt: float, g: Guidance, yaw_rate_max: float) -> None:
        if g.yaw_rad is not None:
            rate_c = YAW_GAIN * wrap_pi(g.yaw_rad - self.yaw)
        elif g.yaw_rate_rad_s is not None:
            rate_c = g.yaw_rate_rad_s
        elif g.auto_yaw and math.hypot(self.vn, self.ve) > 1.0:
            rate_c = YAW_GAIN * wrap_pi(math.atan2(self.ve, self.vn) - self.yaw)
        else:
            rate_c = 0.0
        if self.landed:
            rate_c = 0.0
        rate_c = max(-yaw_rate_max, min(yaw_rate_max, rate_c))
        self.yaw_rate += (rate_c - self.yaw_rate) * min(1.0, dt / YAW_RATE_TAU)
        self.yaw = wrap_pi(self.yaw + self.yaw_rate * dt)

    def _integrate(self, dt: float) -> bool:
        self.n += self.vn * dt
        self.e += self.ve * dt
        self.d += self.vd * dt
        if self.d >= 0.0:
            self.d = 0.0
            if self.vd > 0.0:
                self.vd = 0.0
            if not self.landed:
                self.landed = True
                self.vn = self.ve = 0.0
                return True
        elif self.d < -0.05 and self.landed:
            self.landed = False
            self.took_off = True
        return False

    def attitude(self) -> tuple[float, float, float]:
        """(roll, pitch, yaw) rad from the horizontal acceleration (a multicopter tilts to accelerate)."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        a_fwd = c * self.an + s * self.ae
        a_right = -s * self.an + c * self.ae
        return math.atan2(a_right, G), -math.atan2(a_fwd, G), self.yaw
