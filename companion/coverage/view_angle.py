"""View-angle tracking (eq. 27): u_ψ = ψ̇_D + k·(ψ_D − ψ), the error wrapped to (−π, π].

A tracked angle is driven by this law alone (Theorem 2), never also by the coverage gradient; the
controller removes it from the gradient's variables.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

#: The angles eq. 27 may drive, by state-variable name.
TRACKABLE_ANGLES: tuple[str, ...] = ("yaw", "pan", "tilt")


@dataclass(frozen=True)
class AngleReference:
    """A desired angle ψ_D (rad) and its rate ψ̇_D (rad/s) at the time of the control tick."""

    angle_rad: float
    rate_rad_s: float = 0.0


def wrap_angle_rad(angle_rad: float) -> float:
    """The angle brought into (−π, π]."""
    wrapped = math.remainder(angle_rad, 2.0 * math.pi)  # in [−π, π]
    return math.pi if wrapped == -math.pi else wrapped


def tracking_rate_rad_s(angle_rad: float, reference: AngleReference, gain_per_s: float) -> float:
    """Eq. 27: the commanded rate (rad/s) that makes the error ψ_D − ψ decay as exp(−k t)."""
    if not gain_per_s > 0:
        raise ValueError(f"the view-angle gain k must be positive, got {gain_per_s!r}")
    return reference.rate_rad_s + gain_per_s * wrap_angle_rad(reference.angle_rad - angle_rad)
