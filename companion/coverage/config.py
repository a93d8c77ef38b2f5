"""The per-drone safety and control settings: what a companion's own configuration holds (docs/scenario.md,
"Who holds what")."""

from __future__ import annotations

import math
from dataclasses import dataclass, field


@dataclass(frozen=True)
class Limits:
    """Rate and box limits of one drone. SI units: m, m/s, rad, rad/s; focal length in mm."""

    max_speed_m_s: float = 5.0
    max_climb_m_s: float = 2.0
    max_yaw_rate_rad_s: float = math.radians(30.0)
    max_gimbal_rate_rad_s: float = math.radians(30.0)
    max_zoom_rate_mm_s: float = 10.0
    altitude_m: tuple[float, float] = (5.0, 120.0)
    focal_mm: tuple[float, float] = (1.0, 100.0)
    pan_rad: tuple[float, float] = (math.radians(-60.0), math.radians(60.0))
    tilt_rad: tuple[float, float] = (math.radians(-60.0), math.radians(60.0))
    #: the geofence is Q grown by this margin unless a drone states its own polygon
    geofence_margin_m: float = 20.0


@dataclass(frozen=True)
class Avoidance:
    """Eqs. 30–32: avoidance radius r, detection radius R (metres), and which distance they measure."""

    r_m: float = 30.0
    R_m: float = 35.0
    distance: str = "horizontal"  # or "3d"


@dataclass(frozen=True)
class ViewAngleTarget:
    """Eq. 27: desired angles (rad; None = not tracked), their rates (rad/s) and the gain k (1/s)."""

    yaw_rad: float | None = None
    pan_rad: float | None = None
    tilt_rad: float | None = None
    yaw_rate_rad_s: float = 0.0
    pan_rate_rad_s: float = 0.0
    tilt_rate_rad_s: float = 0.0
    gain_per_s: float = 1.0

    def tracked(self) -> frozenset[str]:
        """Names of the tracked angles (``yaw``, ``pan``, ``tilt``)."""
        return frozenset(n for n in ("yaw", "pan", "tilt") if getattr(self, f"{n}_rad") is not None)


@dataclass(frozen=True)
class ControlGains:
    """Gradient-descent gains: ρ (eq. 23), the cap on footprint motion per tick, the control rate."""

    rho: float = 1.0
    view_angle_gain_per_s: float = 1.0
    max_footprint_step_m: float = 2.0
    rate_hz: float = 10.0
    #: how long the vehicle takes to follow a velocity command (the barrier's reaction allowance), s
    response_time_s: float = 0.5
    extra: dict[str, float] = field(default_factory=dict)
