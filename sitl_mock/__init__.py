"""A pure-Python MAVLink vehicle model (PX4 and ArduPilot flavours) with a gimbal and a camera.

Independent of the rest of ptz-coverage on purpose: it imports nothing from ``companion``, ``gimbal`` or
``mesh``, so a convention error in our client is caught by the tests instead of being mirrored.
See docs/sitl.md.
"""

from __future__ import annotations

from .config import CameraConfig, GimbalConfig, SimConfig, VehicleConfig
from .simulator import Simulator

__all__ = ["CameraConfig", "GimbalConfig", "SimConfig", "Simulator", "VehicleConfig"]
