"""One class per autopilot stack: its modes, failsafes, parameters, limits and command semantics.

Each stack variant is one place to read and change. The vehicle (``sitl_mock.vehicle``) owns the state
and asks its ``Autopilot`` whatever the stacks decide differently.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from .ardupilot import ArduPilot
from .base import Autopilot
from .px4 import PX4

if TYPE_CHECKING:
    from ..vehicle import Vehicle

__all__ = ["PX4", "ArduPilot", "Autopilot", "make_autopilot"]


def make_autopilot(name: str, vehicle: Vehicle) -> Autopilot:
    """The behaviour class for ``name`` ("px4" or "ardupilot")."""
    if name == "px4":
        return PX4(vehicle)
    if name == "ardupilot":
        return ArduPilot(vehicle)
    raise ValueError(f"unknown autopilot {name!r} (px4 or ardupilot)")
