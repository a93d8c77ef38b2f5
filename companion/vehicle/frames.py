"""The swarm frame: local ENU metres about a geodetic origin shared by the swarm (docs/architecture.md,
"Frames and units").

Horizontal position comes from GLOBAL_POSITION_INT latitude/longitude converted about the origin with
pymap3d (WGS-84); z is the height above the origin's ground, relative_alt + (home AMSL − origin AMSL)
(``companion.vehicle.home``; ground assumed flat at the origin's level). Velocities: MAVLink NED -> ENU is
(v_E, v_N, −v_D).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import pymap3d


@dataclass(frozen=True)
class GeodeticOrigin:
    """The swarm frame's origin: WGS-84 latitude/longitude in degrees, altitude AMSL in metres."""

    lat_deg: float
    lon_deg: float
    alt_m: float = 0.0

    def __post_init__(self) -> None:
        if not (-90.0 <= self.lat_deg <= 90.0 and -180.0 <= self.lon_deg <= 180.0):
            raise ValueError(f"origin out of range: lat {self.lat_deg}, lon {self.lon_deg}")
        if not math.isfinite(self.alt_m):
            raise ValueError("origin altitude must be finite")

    def horizontal(self, lat_deg: float, lon_deg: float) -> tuple[float, float]:
        """(x east, y north) in metres of a latitude/longitude."""
        # Evaluated at the origin's altitude: ground is flat at the origin's level, z comes from elsewhere.
        e, n, _u = pymap3d.geodetic2enu(lat_deg, lon_deg, self.alt_m, self.lat_deg, self.lon_deg, self.alt_m)
        return float(e), float(n)

    def to_enu(self, lat_deg: float, lon_deg: float, z_m: float) -> tuple[float, float, float]:
        """(x east, y north, z up) in metres; z is the given height above the origin's ground (the swarm z,
        ``companion.vehicle.home.swarm_z``), not an ENU z."""
        e, n = self.horizontal(lat_deg, lon_deg)
        return e, n, float(z_m)

    def to_geodetic(self, x_m: float, y_m: float) -> tuple[float, float]:
        """(lat_deg, lon_deg) of a swarm-frame ground point."""
        lat, lon, _h = pymap3d.enu2geodetic(x_m, y_m, 0.0, self.lat_deg, self.lon_deg, self.alt_m)
        return float(lat), float(lon)


def ned_to_enu(north: float, east: float, down: float) -> tuple[float, float, float]:
    """A NED vector as ENU."""
    return east, north, -down


def enu_to_ned(x_east: float, y_north: float, z_up: float) -> tuple[float, float, float]:
    """An ENU vector as NED."""
    return y_north, x_east, -z_up


def wrap_pi(angle_rad: float) -> float:
    """An angle wrapped to (−π, π]."""
    a = math.fmod(angle_rad + math.pi, 2.0 * math.pi)
    if a <= 0.0:
        a += 2.0 * math.pi
    return a - math.pi
