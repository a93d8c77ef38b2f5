"""One vehicle's altitudes: its ground, its home and its GPS altitude bias (docs/sitl.md, "Altitude").

The true world: the swarm origin's ground is at ``origin_amsl_m``; the vehicle stands on ground
``ground_m`` above it (a hill, a roof; negative below), which is where it boots, arms and has its home.
Its altitude estimate is AMSL plus ``bias_m``, constant for the boot, so every AMSL value it reports
(GLOBAL_POSITION_INT.alt, GPS_RAW_INT.alt, HOME_POSITION.altitude) carries the bias, and
GLOBAL_POSITION_INT.relative_alt, the difference of two biased values, does not: PX4
``GLOBAL_POSITION_INT.hpp`` sends ``gpos.alt - home.alt``, ArduPilot
``AP_AHRS::get_relative_position_D_home`` the EKF's height over ``_home.alt``.

Heights here are of the vehicle above its launch ground (the model's ``-d``).
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass

#: the largest per-boot GPS altitude bias drawn when none is given (m)
AMSL_BIAS_MAX_M = 3.0


def draw_bias_m(seed: int) -> float:
    """A per-boot AMSL bias in [−AMSL_BIAS_MAX_M, +AMSL_BIAS_MAX_M] m, from the vehicle's seed (its own
    generator: the link and noise draws stay as they were)."""
    return random.Random(f"amsl-bias:{seed}").uniform(-AMSL_BIAS_MAX_M, AMSL_BIAS_MAX_M)


@dataclass
class AltitudeModel:
    """Ground, home and bias of one vehicle (metres)."""

    origin_amsl_m: float
    ground_m: float = 0.0
    bias_m: float = 0.0
    #: true height of the current home above the launch ground (0 until a DO_SET_HOME moves it)
    home_height_m: float = 0.0

    def __post_init__(self) -> None:
        for name in ("origin_amsl_m", "ground_m", "bias_m"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"{name} must be finite")

    @property
    def launch_amsl_m(self) -> float:
        """True AMSL of the launch ground."""
        return self.origin_amsl_m + self.ground_m

    @property
    def home_amsl_m(self) -> float:
        """True AMSL of the home."""
        return self.launch_amsl_m + self.home_height_m

    @property
    def reported_home_amsl_m(self) -> float:
        """HOME_POSITION.altitude: the home as the vehicle's biased estimate has it."""
        return self.home_amsl_m + self.bias_m

    def reported_amsl_m(self, true_amsl_m: float) -> float:
        """An AMSL altitude as the vehicle reports it."""
        return true_amsl_m + self.bias_m

    def relative_alt_m(self, height_m: float) -> float:
        """GLOBAL_POSITION_INT.relative_alt: height above the current home (no bias)."""
        return height_m - self.home_height_m

    def above_origin_m(self, height_m: float) -> float:
        """True height above the swarm origin's ground (the truth's ``z``)."""
        return self.ground_m + height_m

    def set_home_here(self, height_m: float) -> None:
        """Home at the current position (arming; DO_SET_HOME with param1 = 1)."""
        self.home_height_m = height_m

    def set_home_reported(self, reported_amsl_m: float) -> None:
        """Home at an AMSL altitude in the vehicle's own (biased) frame, as a ground station sends it."""
        if not math.isfinite(reported_amsl_m):
            raise ValueError("home altitude must be finite")
        self.home_height_m = reported_amsl_m - self.bias_m - self.launch_amsl_m

    def do_set_home(self, p: tuple[float, ...], height_m: float) -> bool:
        """MAV_CMD_DO_SET_HOME: p1 = 1 the current position, else p7 = AMSL altitude (the vehicle's frame);
        False when neither is usable. Both stacks take it in flight (PX4 Commander ``VEHICLE_CMD_DO_SET_HOME``
        → ``HomePosition::setHomePosition`` / ``setManually``; ArduPilot
        ``GCS_MAVLINK::handle_command_do_set_home``). The horizontal home stays where the vehicle armed."""
        if len(p) >= 1 and math.isfinite(p[0]) and round(p[0]) == 1:
            self.set_home_here(height_m)
            return True
        if len(p) >= 7 and math.isfinite(p[6]):
            self.set_home_reported(p[6])
            return True
        return False


def altitude_for(origin_amsl_m: float, ground_m: float, bias_m: float | None, seed: int) -> AltitudeModel:
    """The altitude model of a vehicle; ``bias_m`` None: drawn for this boot from ``seed``."""
    return AltitudeModel(origin_amsl_m, ground_m, draw_bias_m(seed) if bias_m is None else bias_m)
