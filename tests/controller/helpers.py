"""Small builders for controller tests."""

from __future__ import annotations

import math
from dataclasses import replace

from shapely.geometry import box

from companion.coverage.camera import CameraSpec, CameraState
from companion.coverage.config import Avoidance, ControlGains, Limits
from companion.coverage.controller import ControllerConfig
from companion.coverage.cost import CoverageProblem
from companion.coverage.density import GaussianMixture, GaussianTerm
from companion.coverage.view_angle import AngleReference

REGION = box(-200, -200, 200, 200)
DENSITY = GaussianMixture((GaussianTerm(1.0, (0.0, 20.0), (20.0, 40.0)), GaussianTerm(1.0, (50.0, 50.0), (50.0, 20.0))))
PROBLEM = CoverageProblem(REGION, DENSITY, 1000.0)
ALL = frozenset({"x", "y", "z", "yaw", "pan", "tilt", "focal"})


def config(
    free: frozenset[str] = ALL,
    view_angles: dict[str, AngleReference] | None = None,
    avoidance: Avoidance | None = None,
    problem: CoverageProblem = PROBLEM,
    **limit_overrides: object,
) -> ControllerConfig:
    limits = replace(Limits(), **limit_overrides)  # type: ignore[arg-type]
    return ControllerConfig(
        problem=problem, camera=CameraSpec(), free=free, limits=limits, gains=ControlGains(),
        view_angles=view_angles or {}, avoidance=avoidance,
    )


def state(x: float = 0.0, y: float = 0.0, z: float = 40.0, yaw_deg: float = 0.0, pan_deg: float = 0.0,
          tilt_deg: float = 0.0, focal_mm: float = 8.0) -> CameraState:
    return CameraState(x, y, z, math.radians(yaw_deg), math.radians(pan_deg), math.radians(tilt_deg), focal_mm)
