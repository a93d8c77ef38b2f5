"""Kept only for tests not yet moved onto the harness (``tests/vehicle/test_param_wire.py``): use
``tests.harness.start_vehicle_model`` and ``tests.harness.open_link``."""

from __future__ import annotations

from tests.harness import VehicleModel, open_link, start_vehicle_model

__all__ = ["open_link", "run_sitl"]


def run_sitl(autopilot: str, *extra: str, ready_timeout_s: float = 30.0) -> VehicleModel:
    """``with run_sitl("px4", "--speed", "2") as vm:`` = ``start_vehicle_model("px4", extra=[...])``."""
    return start_vehicle_model(autopilot, extra=extra, ready_timeout_s=ready_timeout_s)
