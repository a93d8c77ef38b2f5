"""The coverage engine: the paper's camera model, cost J, its verified gradient, coverage rates, scenarios.

Pure: numpy and shapely only; no I/O besides reading scenario and density files on request, no asyncio,
no MAVLink, no Zenoh. Import it alone to do research with it::

    from companion.coverage import Scenario
    ev = Scenario.load("paper-case-2").evaluate()
"""

from __future__ import annotations

from companion.coverage.camera import STATE_VARIABLES, CameraSpec, CameraState
from companion.coverage.config import Avoidance, ControlGains, Limits, ViewAngleTarget
from companion.coverage.cost import Camera, CoverageProblem, DroneTerms, QuadratureSettings
from companion.coverage.density import DensityMap, GaussianMixture, GaussianTerm, PolygonDensity, RasterDensity
from companion.coverage.density_files import load_density_file, parse_density_table
from companion.coverage.errors import DensityError, InputError, ScenarioError
from companion.coverage.scenario import DroneSpec, Evaluation, Objective, Scenario, shipped_scenarios

__all__ = [
    "STATE_VARIABLES",
    "Avoidance",
    "Camera",
    "CameraSpec",
    "CameraState",
    "ControlGains",
    "CoverageProblem",
    "DensityError",
    "DensityMap",
    "DroneSpec",
    "DroneTerms",
    "Evaluation",
    "GaussianMixture",
    "GaussianTerm",
    "InputError",
    "Limits",
    "Objective",
    "PolygonDensity",
    "QuadratureSettings",
    "RasterDensity",
    "Scenario",
    "ScenarioError",
    "ViewAngleTarget",
    "load_density_file",
    "parse_density_table",
    "shipped_scenarios",
]
