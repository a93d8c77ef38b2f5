"""The one test harness: a child-process wrapper (``ChildProcess``), one ``wait_until``, and the vehicle
model (``python -m sitl_mock``) started on free loopback ports (``start_vehicle_model`` and the
``vehicle_model`` / ``vehicle_models`` fixtures, registered by the root ``tests/conftest.py``)."""

from tests.harness.proc import REPO, ChildProcess, child_env, running
from tests.harness.vehicle_model import (
    FAST_CLIMB_ARDUPILOT,
    FAST_CLIMB_PX4,
    VehicleModel,
    open_link,
    sitl_param_args,
    start_vehicle_model,
)
from tests.harness.wait import wait_until

__all__ = ["FAST_CLIMB_ARDUPILOT", "FAST_CLIMB_PX4", "REPO", "ChildProcess", "VehicleModel", "child_env", "open_link",
           "running", "sitl_param_args", "start_vehicle_model", "wait_until"]
