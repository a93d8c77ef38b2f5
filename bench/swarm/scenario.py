"""A scenario with N drones on a square grid over one broad Gaussian (for the swarm bench).

The drones start ``spacing_m`` apart (beyond the avoidance radius R), at staggered altitudes, with every
angle free, so each companion runs the full controller: coverage with its overlapping neighbours and
avoidance with the ones within R.
"""

from __future__ import annotations

import math


def grid_scenario(n: int, spacing_m: float = 40.0, name: str | None = None, altitude_m: float = 30.0) -> str:
    """The TOML text of an n-drone scenario (region grows with the grid)."""
    side = math.ceil(math.sqrt(n))
    half = spacing_m * (side - 1) / 2
    extent = half + 150.0
    lines = [
        f'name = "{name or f"grid-{n}"}"',
        "[region]",
        f"polygon = [[{-extent}, {-extent}], [{extent}, {-extent}], [{extent}, {extent}], [{-extent}, {extent}]]",
        "[origin]",
        "lat_deg = 47.397742",
        "lon_deg = 8.545594",
        "alt_m = 488.0",
        "[[density.gaussian]]",
        "weight = 1.0",
        "center = [0.0, 0.0]",
        f"scale = [{half + 60.0}, {half + 60.0}]",
        "[objective]",
        "baseline = 1000.0",
        "aoi_threshold = 0.36787944",
        "target_coverage = 0.99",
        "[avoidance]",
        "r = 20.0",
        "R = 25.0",
        'distance = "horizontal"',
        "[limits]",
        "max_speed_m_s = 5.0",
        "max_climb_m_s = 2.0",
        "max_yaw_rate_deg_s = 30.0",
        "max_gimbal_rate_deg_s = 30.0",
        "altitude_m = [5.0, 120.0]",
        "focal_mm = [1.0, 100.0]",
        "[camera]",
        "sensor_length_mm = 3.0",
        "sensor_width_mm = 5.0",
        "pixels_length = 640",
        "pixels_width = 480",
    ]
    for k in range(n):
        row, col = divmod(k, side)
        lines += [
            "[[drone]]",
            f"id = {k + 1}",
            f"x = {-half + col * spacing_m}",
            f"y = {-half + row * spacing_m}",
            f"z = {altitude_m + 2.0 * (k % 5)}",
            "focal_mm = 8.0",
            'free = ["x", "y", "z", "yaw", "pan", "tilt"]',
        ]
    return "\n".join(lines) + "\n"
