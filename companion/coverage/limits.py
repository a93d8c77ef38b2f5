"""Per-drone limits on a rate command: rate saturation, box limits on the state, the geofence.

Everything acts on rates over one control tick ``dt``: a box limit lowers a rate so that the state after
the tick stays inside its band (and drives a state that is outside back in), the geofence lowers the
horizontal velocity so that the drone, still moving for its response time after the tick, stays inside.
"""

from __future__ import annotations

import numpy as np
import shapely
from numpy.typing import NDArray
from shapely.geometry import Point, Polygon
from shapely.geometry.base import BaseGeometry
from shapely.ops import nearest_points

from companion.coverage.config import Limits

FloatArray = NDArray[np.float64]


def saturate_rates(rates: FloatArray, limits: Limits) -> tuple[FloatArray, set[str]]:
    """Clip a 7-rate vector [vx, vy, vz, yaw, pan, tilt, f] (m/s, rad/s, mm/s) to the drone's limits.

    The horizontal speed is clipped as a vector (direction kept), the others per component (sign kept),
    so a descent direction stays a descent direction. Returns the rates and the names of active limits.
    """
    out = np.asarray(rates, dtype=float).copy()
    active: set[str] = set()
    speed = float(np.hypot(out[0], out[1]))
    if speed > limits.max_speed_m_s:
        out[0:2] *= limits.max_speed_m_s / speed
        active.add("max_speed")
    for index, bound, name in (
        (2, limits.max_climb_m_s, "max_climb"),
        (3, limits.max_yaw_rate_rad_s, "max_yaw_rate"),
        (4, limits.max_gimbal_rate_rad_s, "max_gimbal_rate"),
        (5, limits.max_gimbal_rate_rad_s, "max_gimbal_rate"),
        (6, limits.max_zoom_rate_mm_s, "max_zoom_rate"),
    ):
        if abs(out[index]) > bound:
            out[index] = np.sign(out[index]) * bound
            active.add(name)
    return out, active


def box_limited_rate(value: float, rate: float, band: tuple[float, float], dt_s: float) -> tuple[float, bool]:
    """The rate limited so that value + rate·dt stays in [lo, hi]; outside the band, a rate back into it
    (the full step back, which the caller's saturation then bounds). Returns (rate, limited)."""
    lo, hi = band
    nxt = value + rate * dt_s
    if (nxt > hi and rate > 0) or value > hi:
        return (hi - value) / dt_s, True
    if (nxt < lo and rate < 0) or value < lo:
        return (lo - value) / dt_s, True
    return rate, False


def default_geofence(region: Polygon, margin_m: float) -> Polygon:
    """Q grown by the margin (metres): the fence a drone may never be commanded out of."""
    grown = region.buffer(margin_m, join_style="mitre") if margin_m > 0 else region
    return grown if isinstance(grown, Polygon) else Polygon(grown.convex_hull)


def _inside(fence: BaseGeometry, x: float, y: float) -> bool:
    return bool(shapely.contains_xy(fence, x, y))


def limit_to_geofence(
    position_xy: FloatArray, velocity_xy: FloatArray, fence: Polygon, horizon_s: float
) -> tuple[FloatArray, bool]:
    """A horizontal velocity that keeps p + v·horizon inside the fence.

    Outside the fence (never by this controller's doing), the velocity points back to the nearest fence
    point. Inside, a velocity that would leave is replaced by the one to the nearest point a little inside
    the fence (sliding along the boundary), then shortened by bisection until the end point is inside.
    """
    x, y = float(position_xy[0]), float(position_xy[1])
    v = np.asarray(velocity_xy, dtype=float).copy()
    if not _inside(fence, x, y):
        target = nearest_points(fence, Point(x, y))[0]
        back = np.array([target.x - x, target.y - y]) / horizon_s
        return back, True
    ex, ey = x + v[0] * horizon_s, y + v[1] * horizon_s
    if _inside(fence, ex, ey):
        return v, False
    shrunk = fence.buffer(-min(0.5, 0.05 * np.sqrt(fence.area)))
    if not shrunk.is_empty:
        target = nearest_points(shrunk, Point(ex, ey))[0]
        slide = np.array([target.x - x, target.y - y]) / horizon_s
        if np.hypot(*slide) <= np.hypot(*v) + 1e-9:
            v = slide
    lo, hi = 0.0, 1.0
    if not _inside(fence, x + v[0] * horizon_s, y + v[1] * horizon_s):
        for _ in range(30):
            mid = 0.5 * (lo + hi)
            if _inside(fence, x + mid * v[0] * horizon_s, y + mid * v[1] * horizon_s):
                lo = mid
            else:
                hi = mid
        v = v * lo
    return v, True


def geofence_scale(
    position_xy: FloatArray, velocity_xy: FloatArray, fence: Polygon, horizon_s: float
) -> float:
    """The largest s in [0, 1] (to 1e-6) with p + s·v·horizon inside the fence; 1 if already inside, 0 if
    the drone itself is outside."""
    x, y = float(position_xy[0]), float(position_xy[1])
    vx, vy = float(velocity_xy[0]) * horizon_s, float(velocity_xy[1]) * horizon_s
    if _inside(fence, x + vx, y + vy):
        return 1.0
    if not _inside(fence, x, y):
        return 0.0
    lo, hi = 0.0, 1.0
    for _ in range(20):
        mid = 0.5 * (lo + hi)
        if _inside(fence, x + mid * vx, y + mid * vy):
            lo = mid
        else:
            hi = mid
    return lo
