"""Scenario files (docs/scenario.md) and the engine's library API (docs/api.md).

    from companion.coverage import Scenario
    sc = Scenario.load("paper-case-2")      # a path, or the name of a shipped scenario
    ev = sc.evaluate()
    ev.cost, ev.gradients[1], ev.footprints[1], ev.coverage["area"], ev.coverage["weighted"]

Every key of the file is checked; an error names the file and the key, and nothing is half loaded.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from functools import cached_property
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
from shapely.geometry import Polygon
from shapely.geometry.base import BaseGeometry

from companion.coverage.camera import STATE_VARIABLES, CameraSpec, CameraState
from companion.coverage.config import Avoidance, ControlGains, Limits, ViewAngleTarget
from companion.coverage.cost import Camera, CoverageProblem, DroneTerms
from companion.coverage.coverage_rate import area_coverage
from companion.coverage.density import DensityMap
from companion.coverage.density_files import Origin, parse_density_table, polygon_from_ring
from companion.coverage.errors import DensityError, ScenarioError
from companion.coverage.fields import Fields

FloatArray = np.ndarray

DEFAULT_AOI_THRESHOLD = math.exp(-1.0)


@dataclass(frozen=True)
class Objective:
    """What J rewards. ``baseline_m2_per_px`` is Y of eq. 11 (from ``gsd_cm`` as (gsd/100)² when given)."""

    baseline_m2_per_px: float
    aoi_threshold: float = DEFAULT_AOI_THRESHOLD
    target_coverage: float | None = None
    gsd_cm: float | None = None
    #: penalise the part of a footprint outside Q (beyond the paper; see docs/controller.md)
    keep_footprints_inside: bool = False


@dataclass(frozen=True)
class DroneSpec:
    """One drone of a scenario: its start, camera, what it may move, what it tracks, its limits."""

    id: int
    initial: CameraState
    camera: CameraSpec
    free: frozenset[str]
    view_angle: ViewAngleTarget | None
    limits: Limits


@dataclass(frozen=True)
class Evaluation:
    """Cost, gradients, footprints and coverage of one configuration (docs/api.md)."""

    cost: float
    gradients: dict[int, FloatArray]
    footprints: dict[int, Polygon]
    coverage: dict[str, float]
    terms: dict[int, DroneTerms] = field(repr=False, default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        """The ``ptzcov eval --json`` object."""
        return {
            "cost": self.cost,
            "coverage": dict(self.coverage),
            "drones": [
                {
                    "id": drone_id,
                    "gradient": dict(zip(STATE_VARIABLES, (float(g) for g in grad), strict=True)),
                    "footprint": _footprint_coords(self.footprints[drone_id]),
                }
                for drone_id, grad in self.gradients.items()
            ],
        }


@dataclass(frozen=True)
class Scenario:
    """A coverage problem: region, density, objective, drones, and the shared limits and gains."""

    name: str
    region: Polygon
    density: DensityMap
    objective: Objective
    drones: tuple[DroneSpec, ...]
    avoidance: Avoidance | None = None
    control: ControlGains = field(default_factory=ControlGains)
    origin: Origin | None = None
    source: str = "<memory>"

    @classmethod
    def load(cls, path_or_name: str | Path) -> Scenario:
        """Read a scenario file, or a shipped scenario by name (``paper-case-2``)."""
        path = resolve_scenario_path(path_or_name)
        source = str(path)
        try:
            data = tomllib.loads(path.read_text(encoding="utf-8"))
        except tomllib.TOMLDecodeError as exc:
            raise ScenarioError(source, "", f"is not valid TOML: {exc}") from None
        except UnicodeDecodeError as exc:
            raise ScenarioError(source, "", f"is not UTF-8 text: {exc}") from None
        return cls.from_dict(data, source, path.parent)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], source: str = "<memory>", base_dir: Path | None = None) -> Scenario:
        """Build from an already parsed table (same keys as the file)."""
        return _parse(data, source, base_dir or Path.cwd())

    @cached_property
    def problem(self) -> CoverageProblem:
        """The CoverageProblem (region, density, Y) shared by every drone."""
        return CoverageProblem(self.region, self.density, self.objective.baseline_m2_per_px)

    @cached_property
    def area_of_interest(self) -> BaseGeometry:
        """{q ∈ Q : φ(q) ≥ aoi_threshold}."""
        return self.density.area_of_interest(self.region, self.objective.aoi_threshold)

    def drone(self, drone_id: int) -> DroneSpec:
        for d in self.drones:
            if d.id == drone_id:
                return d
        raise KeyError(drone_id)

    def initial_states(self) -> dict[int, CameraState]:
        return {d.id: d.initial for d in self.drones}

    def cameras(self, states: Mapping[int, CameraState] | None = None) -> dict[int, Camera]:
        states = states or self.initial_states()
        return {d.id: Camera(d.camera, states[d.id]) for d in self.drones}

    def evaluate(self, states: Mapping[int, CameraState] | None = None) -> Evaluation:
        """Cost, gradients, footprints and coverage, at the initial states or the ones given."""
        cameras = self.cameras(states)
        problem = self.problem
        cost, terms = problem.cost_and_gradients(cameras)
        footprints = {k: problem.footprint(c) for k, c in cameras.items()}
        mass = problem.density_mass
        coverage = {
            "area": area_coverage(self.area_of_interest, footprints.values()),
            "weighted": float(sum(t.covered_mass for t in terms.values()) / mass) if mass > 0 else 0.0,
        }
        return Evaluation(cost, {k: t.gradient for k, t in terms.items()}, footprints, coverage, terms)

    def with_density(self, density: DensityMap) -> Scenario:
        """The same scenario with another map (the operator's ``density set``)."""
        scenario = replace(self, density=density)
        scenario.__dict__.pop("problem", None)
        scenario.__dict__.pop("area_of_interest", None)
        return scenario


def shipped_scenarios() -> list[str]:
    """Names of the scenarios that ship with the package."""
    folder = resources.files("companion.scenarios")
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".toml"))


def resolve_scenario_path(path_or_name: str | Path) -> Path:
    """A path as given if it exists, else the shipped scenario of that name."""
    path = Path(path_or_name)
    if path.is_file():
        return path
    name = str(path_or_name)
    if "/" not in name and "\\" not in name:
        candidate = resources.files("companion.scenarios") / f"{name.removesuffix('.toml')}.toml"
        if candidate.is_file():
            return Path(str(candidate))
    raise ScenarioError(
        name, "", f"no such file, and no shipped scenario of that name (shipped: {', '.join(shipped_scenarios())})"
    )


# -- parsing -------------------------------------------------------------------------------------------


def _parse(data: Mapping[str, Any], source: str, base_dir: Path) -> Scenario:
    top = Fields(data, source, "", ScenarioError)
    name = top.string("name", Path(source).stem)

    origin = None
    origin_f = top.sub("origin")
    if origin_f is not None:
        origin = (
            origin_f.number("lat_deg", minimum=-90, maximum=90),
            origin_f.number("lon_deg", minimum=-180, maximum=180),
            origin_f.number("alt_m", 0.0),
        )
        origin_f.done()

    region_f = top.sub("region", optional=False)
    assert region_f is not None
    try:
        region = polygon_from_ring(region_f.raw("polygon"), source, "region.polygon")
    except DensityError as exc:
        raise ScenarioError(source, exc.key, exc.message) from None
    region_f.done()

    try:
        density = parse_density_table(top.raw("density"), source, "density", origin, base_dir)
    except DensityError as exc:
        if exc.source == source:
            raise ScenarioError(source, exc.key, exc.message) from None
        raise ScenarioError(source, "density.file", str(exc)) from None

    objective = _objective(top.sub("objective", optional=False), source)
    limits = parse_limits(top.sub("limits"), Limits())
    camera = parse_camera(top.sub("camera"), CameraSpec(), source)

    avoidance = parse_avoidance(top.sub("avoidance"))
    control = parse_control(top.sub("control"))

    raw_drones = top.raw("drone")
    if not isinstance(raw_drones, list) or not raw_drones:
        raise ScenarioError(source, "drone", "must be a non-empty array of tables ([[drone]])")
    drones = []
    seen: set[int] = set()
    for index, raw in enumerate(raw_drones):
        drone = _drone(Fields(raw, source, f"drone[{index}]", ScenarioError), limits, camera, control)
        if drone.id in seen:
            raise ScenarioError(source, f"drone[{index}].id", f"drone id {drone.id} is used twice")
        seen.add(drone.id)
        drones.append(drone)
    top.done()
    if avoidance is not None:
        _check_start_separation(drones, avoidance, source)
    return Scenario(name, region, density, objective, tuple(drones), avoidance, control, origin, source)


def parse_avoidance(av: Fields | None) -> Avoidance | None:
    """An ``[avoidance]`` table (r, R, distance) or None when absent."""
    if av is None:
        return None
    avoidance = Avoidance(
        av.number("r", positive=True), av.number("R", positive=True),
        av.string("distance", "horizontal", choices=("horizontal", "3d")),
    )
    if not avoidance.R_m > avoidance.r_m:
        raise av.fail("R", f"must be larger than r ({avoidance.R_m} <= {avoidance.r_m})")
    av.done()
    return avoidance


def parse_control(cf: Fields | None, base: ControlGains | None = None) -> ControlGains:
    """A ``[control]`` table of gains; absent keys keep ``base`` (the defaults)."""
    control = base or ControlGains()
    if cf is None:
        return control
    control = ControlGains(
        rho=cf.number("rho", control.rho, positive=True),
        view_angle_gain_per_s=cf.number("view_angle_gain", control.view_angle_gain_per_s, positive=True),
        max_footprint_step_m=cf.number("max_footprint_step_m", control.max_footprint_step_m, positive=True),
        rate_hz=cf.number("rate_hz", control.rate_hz, minimum=1.0, maximum=50.0),
        response_time_s=cf.number("response_time_s", control.response_time_s, minimum=0.0),
    )
    cf.done()
    return control


def _objective(f: Fields | None, source: str) -> Objective:
    assert f is not None
    has_baseline, has_gsd = f.has("baseline"), f.has("gsd_cm")
    if has_baseline and has_gsd:
        raise f.fail("gsd_cm", "give either baseline or gsd_cm, not both")
    if not (has_baseline or has_gsd):
        raise f.fail("baseline", "is required (or give gsd_cm)")
    gsd = f.number("gsd_cm", None, positive=True)
    baseline = f.number("baseline", positive=True) if has_baseline else (gsd / 100.0) ** 2
    objective = Objective(
        baseline_m2_per_px=baseline,
        aoi_threshold=f.number("aoi_threshold", DEFAULT_AOI_THRESHOLD, positive=True),
        target_coverage=f.number("target_coverage", None, positive=True, maximum=1.0),
        gsd_cm=gsd,
        keep_footprints_inside=_boolean(f, "keep_footprints_inside", False),
    )
    f.done()
    return objective


def _boolean(f: Fields, name: str, default: bool) -> bool:
    value = f.raw(name, default)
    if not isinstance(value, bool):
        raise f.fail(name, f"must be true or false, got {value!r}")
    return value


def _deg_pair(f: Fields, name: str, default_rad: tuple[float, float]) -> tuple[float, float]:
    if not f.has(name):
        return default_rad
    lo, hi = f.pair(name, ordered=True)
    return (math.radians(lo), math.radians(hi))


def parse_limits(f: Fields | None, base: Limits) -> Limits:
    """A ``[limits]`` table (degrees where the key says so); absent keys keep ``base``."""
    if f is None:
        return base
    limits = Limits(
        max_speed_m_s=f.number("max_speed_m_s", base.max_speed_m_s, positive=True),
        max_climb_m_s=f.number("max_climb_m_s", base.max_climb_m_s, positive=True),
        max_yaw_rate_rad_s=math.radians(
            f.number("max_yaw_rate_deg_s", math.degrees(base.max_yaw_rate_rad_s), positive=True)
        ),
        max_gimbal_rate_rad_s=math.radians(
            f.number("max_gimbal_rate_deg_s", math.degrees(base.max_gimbal_rate_rad_s), positive=True)
        ),
        max_zoom_rate_mm_s=f.number("max_zoom_rate_mm_s", base.max_zoom_rate_mm_s, positive=True),
        altitude_m=f.pair("altitude_m", base.altitude_m, ordered=True),
        focal_mm=f.pair("focal_mm", base.focal_mm, ordered=True),
        pan_rad=_deg_pair(f, "pan_deg", base.pan_rad),
        tilt_rad=_deg_pair(f, "tilt_deg", base.tilt_rad),
        geofence_margin_m=f.number("geofence_margin_m", base.geofence_margin_m, minimum=0.0),
    )
    if limits.altitude_m[0] <= 0:
        raise f.fail("altitude_m", "the lower altitude limit must be above the ground (> 0)")
    if limits.focal_mm[0] <= 0:
        raise f.fail("focal_mm", "focal lengths must be positive")
    if not (math.degrees(limits.pan_rad[0]) > -90 and math.degrees(limits.pan_rad[1]) < 90):
        raise f.fail("pan_deg", "pan limits must lie within (-90, 90) degrees")
    if not (math.degrees(limits.tilt_rad[0]) > -90 and math.degrees(limits.tilt_rad[1]) < 90):
        raise f.fail("tilt_deg", "tilt limits must lie within (-90, 90) degrees")
    f.done()
    return limits


def parse_camera(f: Fields | None, base: CameraSpec, source: str = "") -> CameraSpec:
    """A ``[camera]`` table; absent keys keep ``base``."""
    if f is None:
        return base
    spec = CameraSpec(
        sensor_length_mm=f.number("sensor_length_mm", base.sensor_length_mm, positive=True),
        sensor_width_mm=f.number("sensor_width_mm", base.sensor_width_mm, positive=True),
        pixels_length=f.integer("pixels_length", base.pixels_length, minimum=1),
        pixels_width=f.integer("pixels_width", base.pixels_width, minimum=1),
    )
    f.done()
    return spec


def _drone(f: Fields, limits_base: Limits, camera_base: CameraSpec, control: ControlGains) -> DroneSpec:
    drone_id = f.integer("id", minimum=1)
    limits = parse_limits(f.sub("limits"), limits_base)
    camera = parse_camera(f.sub("camera"), camera_base, f.source)
    state = CameraState(
        x=f.number("x"),
        y=f.number("y"),
        z=f.number("z", positive=True),
        yaw_rad=math.radians(f.number("yaw_deg", 0.0)),
        pan_rad=math.radians(f.number("pan_deg", 0.0, minimum=-89.0, maximum=89.0)),
        tilt_rad=math.radians(f.number("tilt_deg", 0.0, minimum=-89.0, maximum=89.0)),
        focal_mm=f.number("focal_mm", 8.0, positive=True),
    )
    lo, hi = limits.focal_mm
    if not lo <= state.focal_mm <= hi:
        raise f.fail("focal_mm", f"{state.focal_mm} is outside the focal range [{lo}, {hi}] mm")
    lo, hi = limits.altitude_m
    if not lo <= state.z <= hi:
        raise f.fail("z", f"{state.z} m is outside the altitude band [{lo}, {hi}] m")
    free_raw = f.raw("free", ["x", "y", "z"])
    if not isinstance(free_raw, list) or not all(isinstance(v, str) for v in free_raw):
        raise f.fail("free", f"must be a list of variable names, got {free_raw!r}")
    unknown = [v for v in free_raw if v not in STATE_VARIABLES]
    if unknown:
        raise f.fail("free", f"unknown variable {unknown[0]!r} (names: {' '.join(STATE_VARIABLES)})")
    free = frozenset(free_raw)
    view = None
    vf = f.sub("view_angle")
    if vf is not None:
        angles = {}
        for axis in ("yaw", "pan", "tilt"):
            value = vf.number(f"{axis}_deg", None)
            angles[axis] = None if value is None else math.radians(value)
            if value is not None and axis in free:
                raise vf.fail(f"{axis}_deg", f"{axis} is tracked by eq. 27, so it must not also be in `free`")
        rates = {axis: math.radians(vf.number(f"{axis}_rate_deg_s", 0.0)) for axis in ("yaw", "pan", "tilt")}
        gain = vf.number("gain", control.view_angle_gain_per_s, positive=True)
        vf.done()
        view = ViewAngleTarget(
            angles["yaw"], angles["pan"], angles["tilt"], rates["yaw"], rates["pan"], rates["tilt"], gain
        )
        if not view.tracked():
            raise f.fail("view_angle", "must give at least one of yaw_deg, pan_deg, tilt_deg")
    f.done()
    return DroneSpec(drone_id, state, camera, free, view, limits)


def _check_start_separation(drones: list[DroneSpec], avoidance: Avoidance, source: str) -> None:
    """Theorem 3 assumes every pair starts more than r apart."""
    for a_index, a in enumerate(drones):
        for b in drones[a_index + 1 :]:
            dx, dy, dz = a.initial.x - b.initial.x, a.initial.y - b.initial.y, a.initial.z - b.initial.z
            d = math.hypot(dx, dy) if avoidance.distance == "horizontal" else math.sqrt(dx * dx + dy * dy + dz * dz)
            if d <= avoidance.r_m:
                raise ScenarioError(
                    source, "drone",
                    f"drones {a.id} and {b.id} start {d:.1f} m apart, not more than avoidance.r = {avoidance.r_m} m",
                )


def _footprint_coords(polygon: Polygon) -> list[list[float]]:
    if polygon.is_empty:
        return []
    return [[float(x), float(y)] for x, y in list(polygon.exterior.coords)[:-1]]
