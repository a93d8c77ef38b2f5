"""The drone's home altitude, and the swarm z it gives (docs/architecture.md, "Frames and units").

z = relative_alt + (home AMSL − origin AMSL): relative_alt counts from the drone's own home, which both
stacks put where the drone arms, so drones launched from uneven ground have different references; adding
the home's height above the swarm origin's ground gives every drone the same one.

Home AMSL is HOME_POSITION.altitude, or ``configured_amsl_m`` (``vehicle.home_amsl_m``) where the vehicle's
GPS altitude is not trusted: HOME_POSITION and GLOBAL_POSITION_INT.alt carry the receiver's bias, and z
with them is off by it (relative_alt itself has none). Either way z waits for a HOME_POSITION: before the
stack has a home, its relative_alt is not above home at all (PX4 sends the AMSL altitude, ArduPilot the
barometer's height; docs/sitl.md, "Altitude").

A home that moves is followed: relative_alt always counts from the stack's current home (PX4
``gpos.alt − home.alt``, ArduPilot ``get_relative_position_D_home``), so z stays continuous when the home
AMSL it adds moves with it. A configured home moves by the same amount once the vehicle is armed (in the
vehicle's frame the bias cancels in the difference); on the ground, and at the arming reset, the
configured value stands as given (the drone is on its surveyed launch point). A move of more than
``HOME_CHANGE_WARN_M`` while armed, after the arming reset, is reported as an in-flight change.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

#: a home moving by more than this while armed (m) is logged as a warning
HOME_CHANGE_WARN_M = 0.5
#: the sources of the home altitude z uses (VehicleState.home_source)
SOURCE_HOME_POSITION = "HOME_POSITION"
SOURCE_CONFIGURED = "configured"


def swarm_z(relative_alt_m: float, home_amsl_m: float, origin_amsl_m: float) -> float:
    """Height above the swarm origin's ground: relative_alt + (home AMSL − origin AMSL)."""
    return relative_alt_m + (home_amsl_m - origin_amsl_m)


@dataclass(frozen=True)
class HomeChange:
    """HOME_POSITION.altitude moved (metres AMSL, in the vehicle's frame)."""

    old_m: float
    new_m: float
    in_flight: bool  # armed, after the arming reset: the stack moved its home in the air
    at_arming: bool  # the reset both stacks make when the vehicle arms
    home_amsl_m: float  # the home AMSL z uses from now on

    @property
    def delta_m(self) -> float:
        return self.new_m - self.old_m

    @property
    def warn(self) -> bool:
        """An in-flight move of more than HOME_CHANGE_WARN_M: logged as a warning."""
        return self.in_flight and abs(self.delta_m) > HOME_CHANGE_WARN_M

    def text(self, source: str) -> str:
        where = "in flight" if self.in_flight else "at arming" if self.at_arming else "on the ground"
        return (f"HOME_POSITION altitude moved {where} by {self.delta_m:+.2f} m ({self.old_m:.2f} -> "
                f"{self.new_m:.2f} m AMSL); z now uses home {self.home_amsl_m:.2f} m AMSL ({source})")


class HomeAltitude:
    """Tracks HOME_POSITION.altitude and the arming state; gives the home AMSL z uses. Not thread-safe (the
    state tracker's lock covers it)."""

    def __init__(self, origin_amsl_m: float, configured_amsl_m: float | None = None) -> None:
        if not math.isfinite(origin_amsl_m):
            raise ValueError("origin altitude must be finite")
        if configured_amsl_m is not None and not math.isfinite(configured_amsl_m):
            raise ValueError("configured home altitude must be finite")
        self.origin_amsl_m = origin_amsl_m
        self.configured_amsl_m = configured_amsl_m
        self.reported_m: float | None = None  # the last HOME_POSITION.altitude
        self._reference_m = 0.0  # HOME_POSITION.altitude when the configured value was last true
        self._armed = False
        self._await_arm_reset = False

    @property
    def source(self) -> str | None:
        if self.reported_m is None:
            return None
        return SOURCE_HOME_POSITION if self.configured_amsl_m is None else SOURCE_CONFIGURED

    @property
    def amsl_m(self) -> float | None:
        """The home AMSL z adds (None until the vehicle reported a home)."""
        if self.reported_m is None:
            return None
        if self.configured_amsl_m is None:
            return self.reported_m
        return self.configured_amsl_m + (self.reported_m - self._reference_m)

    def z(self, relative_alt_m: float) -> float | None:
        """The swarm z of a relative_alt (None while the home is unknown)."""
        home = self.amsl_m
        return None if home is None else swarm_z(relative_alt_m, home, self.origin_amsl_m)

    def set_armed(self, armed: bool) -> None:
        """HEARTBEAT's armed flag: the next HOME_POSITION after arming is the stack's arming reset."""
        if armed and not self._armed:
            self._await_arm_reset = True
        elif not armed:
            self._await_arm_reset = False
        self._armed = armed

    def update(self, altitude_m: float) -> HomeChange | None:
        """A HOME_POSITION.altitude (m); the change it makes, if any."""
        if not math.isfinite(altitude_m):
            return None
        old = self.reported_m
        self.reported_m = altitude_m
        at_arming = self._await_arm_reset
        self._await_arm_reset = False
        if old is None or at_arming or not self._armed:
            self._reference_m = altitude_m  # where the drone stands: the configured value is true as given
        if old is None or abs(altitude_m - old) < 1e-3:
            return None
        in_flight = self._armed and not at_arming
        home = self.amsl_m
        assert home is not None
        return HomeChange(old, altitude_m, in_flight, at_arming, home)
