"""The in-process kinematic simulation: χ̇ = u under each drone's limits, at a fixed control rate.

Every tick each drone runs ``controller_step`` on what it would know on a real swarm: its own state (read
back, exact here) and its neighbours' states and footprints as last published — one tick old, with that
age — from which the controller uses the footprints that overlap its own and the positions within R.
The commanded rates are then integrated over the tick (the vehicle follows them exactly; the barrier
still allows for the configured response time). The run stops at the scenario's ``target_coverage``
(area coverage) or at the time limit.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from itertools import combinations

import numpy as np
import shapely
from numpy.typing import NDArray
from shapely.geometry import Polygon

from companion.coverage.avoidance import pair_distances
from companion.coverage.camera import CameraState
from companion.coverage.controller import (
    Command,
    ControllerConfig,
    Neighbour,
    controller_step,
    view_angle_references,
)
from companion.coverage.cost import Camera, CoverageProblem, QuadratureSettings
from companion.coverage.coverage_rate import area_coverage
from companion.coverage.limits import default_geofence
from companion.coverage.scenario import Scenario
from companion.coverage.view_angle import wrap_angle_rad

FloatArray = NDArray[np.float64]

#: w of the keep-inside penalty (m² of footprint outside Q counted as m² of uncovered density-1 area)
KEEP_INSIDE_WEIGHT = 1.0


@dataclass(frozen=True)
class SimSettings:
    """How to run: time limit (s), control rate (Hz; None = the scenario's), how often the density-weighted
    coverage is sampled (s), and whether to stop at the target coverage."""

    duration_s: float = 300.0
    rate_hz: float | None = None
    sample_period_s: float = 1.0
    stop_at_target: bool = True
    #: override the scenario's keep_footprints_inside (None = as the scenario says)
    keep_footprints_inside: bool | None = None


@dataclass
class Violation:
    """A safety-invariant breach: kind, drones involved, first time (s), worst value and how many ticks."""

    kind: str
    drones: tuple[int, ...]
    first_t_s: float
    worst: float
    ticks: int = 1

    def to_json(self) -> dict[str, object]:
        return {"kind": self.kind, "drones": list(self.drones), "first_t_s": round(self.first_t_s, 3),
                "worst": round(self.worst, 3), "ticks": self.ticks}


@dataclass
class SimResult:
    """Everything a run produced: per-tick histories and the summary numbers."""

    scenario: Scenario
    rate_hz: float
    drone_ids: tuple[int, ...]
    times_s: list[float] = field(default_factory=list)
    states: list[FloatArray] = field(default_factory=list)  # per tick, (n, 7)
    area_coverage: list[float] = field(default_factory=list)
    pair_horizontal_m: list[FloatArray] = field(default_factory=list)  # per tick, one per pair
    pair_3d_m: list[FloatArray] = field(default_factory=list)
    coverage_rows: list[tuple[float, float, float]] = field(default_factory=list)  # [t, area, weighted]
    active_limits: list[dict[int, frozenset[str]]] = field(default_factory=list)
    violations: dict[tuple[str, tuple[int, ...]], Violation] = field(default_factory=dict)
    reached_target: bool = False
    steps: int = 0

    @property
    def pairs(self) -> list[tuple[int, int]]:
        return list(combinations(self.drone_ids, 2))

    @property
    def sim_time_s(self) -> float:
        return self.times_s[-1] if self.times_s else 0.0

    def final_states(self) -> dict[int, CameraState]:
        return {i: CameraState.from_vector(v) for i, v in zip(self.drone_ids, self.states[-1], strict=True)}

    def states_at(self, index: int) -> dict[int, CameraState]:
        return {i: CameraState.from_vector(v) for i, v in zip(self.drone_ids, self.states[index], strict=True)}

    def min_separation_m(self) -> tuple[float, float]:
        """(horizontal, 3-D) minimum over every pair and tick; inf with one drone."""
        if not self.pair_horizontal_m or not len(self.pair_horizontal_m[0]):
            return math.inf, math.inf
        return float(np.min(self.pair_horizontal_m)), float(np.min(self.pair_3d_m))


#: the controller's quadrature: J to ~1e-7 relative, 3× cheaper than the engine's default on large footprints
CONTROL_QUADRATURE = QuadratureSettings(triangle_order=4, segment_order=4, density_fraction=1.0, height_fraction=1.0)


def control_problem(scenario: Scenario) -> CoverageProblem:
    """The CoverageProblem a companion's controller uses (the scenario's, with CONTROL_QUADRATURE)."""
    return CoverageProblem(
        scenario.region, scenario.density, scenario.objective.baseline_m2_per_px, quadrature=CONTROL_QUADRATURE
    )


def controller_configs(scenario: Scenario, keep_inside: bool | None = None) -> dict[int, ControllerConfig]:
    """Each drone's controller configuration, as its companion would hold it."""
    inside = scenario.objective.keep_footprints_inside if keep_inside is None else keep_inside
    problem = control_problem(scenario)
    configs = {}
    for d in scenario.drones:
        view = d.view_angle
        configs[d.id] = ControllerConfig(
            problem=problem,
            camera=d.camera,
            free=d.free,
            limits=d.limits,
            gains=scenario.control,
            view_angles=view_angle_references(view),
            view_angle_gain_per_s=view.gain_per_s if view is not None else scenario.control.view_angle_gain_per_s,
            avoidance=scenario.avoidance,
            geofence=default_geofence(scenario.region, d.limits.geofence_margin_m),
            keep_inside_weight=KEEP_INSIDE_WEIGHT if inside else 0.0,
        )
    return configs


def run_kinematic(
    scenario: Scenario,
    settings: SimSettings | None = None,
    progress: Callable[[float, float], None] | None = None,
) -> SimResult:
    """Simulate the scenario; ``progress(t_s, area_coverage)`` is called every tick."""
    settings = settings or SimSettings()
    rate = settings.rate_hz or scenario.control.rate_hz
    dt = 1.0 / rate
    max_steps = math.ceil(settings.duration_s * rate - 1e-9)
    configs = controller_configs(scenario, settings.keep_footprints_inside)
    ids = tuple(d.id for d in scenario.drones)
    specs = {d.id: d.camera for d in scenario.drones}
    problem = scenario.problem
    aoi = scenario.area_of_interest
    target = scenario.objective.target_coverage
    result = SimResult(scenario, rate, ids)
    states = np.array([scenario.drone(i).initial.as_vector() for i in ids])
    # what each drone last published: its state and footprint, and when
    published: dict[int, tuple[CameraState, Polygon, float]] = {}
    next_sample = 0.0

    def footprints_of(vectors: FloatArray) -> dict[int, Polygon]:
        return {i: problem.footprint(Camera(specs[i], CameraState.from_vector(v)))
                for i, v in zip(ids, vectors, strict=True)}

    def record(t: float, vectors: FloatArray, fps: dict[int, Polygon]) -> float:
        area = area_coverage(aoi, fps.values())
        result.times_s.append(t)
        result.states.append(vectors.copy())
        result.area_coverage.append(area)
        h, d3 = pair_distances(vectors)
        result.pair_horizontal_m.append(h)
        result.pair_3d_m.append(d3)
        _check_invariants(result, t, vectors, h, d3, configs)
        return area

    def sample_weighted(t: float, vectors: FloatArray, area: float) -> None:
        cams = {i: Camera(specs[i], CameraState.from_vector(v)) for i, v in zip(ids, vectors, strict=True)}
        _, terms = problem.cost_and_gradients(cams)
        mass = problem.density_mass
        weighted = sum(tm.covered_mass for tm in terms.values()) / mass if mass > 0 else 0.0
        result.coverage_rows.append((t, area, float(weighted)))

    t = 0.0
    fps = footprints_of(states)
    area = record(t, states, fps)
    for k, i in enumerate(ids):
        published[i] = (CameraState.from_vector(states[k]), fps[i], t)
    for step in range(max_steps + 1):
        if t + 1e-9 >= next_sample:
            sample_weighted(t, states, area)
            next_sample += settings.sample_period_s
        if progress is not None:
            progress(t, area)
        if settings.stop_at_target and target is not None and area >= target:
            result.reached_target = True
            break
        if step == max_steps:
            break
        commands: dict[int, Command] = {}
        for k, i in enumerate(ids):
            neighbours = [
                Neighbour(j, st, specs[j], fp, age_s=t - stamp + dt)
                for j, (st, fp, stamp) in published.items()
                if j != i
            ]
            commands[i] = controller_step(CameraState.from_vector(states[k]), neighbours, configs[i], dt)
        for k, i in enumerate(ids):
            states[k] = states[k] + commands[i].rates() * dt
            states[k, 3] = wrap_angle_rad(float(states[k, 3]))
        result.active_limits.append({i: c.diagnostics.active_limits for i, c in commands.items()})
        t = (step + 1) * dt
        result.steps = step + 1
        fps = footprints_of(states)
        area = record(t, states, fps)
        for k, i in enumerate(ids):
            published[i] = (CameraState.from_vector(states[k]), fps[i], t)
    if not result.coverage_rows or result.coverage_rows[-1][0] < t - 1e-9:
        sample_weighted(t, states, area)
    if target is not None and area >= target:
        result.reached_target = True
    return result


def _violate(
    result: SimResult, kind: str, drones: tuple[int, ...], t: float, value: float, worse_is_lower: bool
) -> None:
    key = (kind, drones)
    v = result.violations.get(key)
    if v is None:
        result.violations[key] = Violation(kind, drones, t, value)
    else:
        v.ticks += 1
        v.worst = min(v.worst, value) if worse_is_lower else max(v.worst, value)


def _check_invariants(
    result: SimResult, t: float, vectors: FloatArray, horizontal: FloatArray, d3: FloatArray,
    configs: dict[int, ControllerConfig],
) -> None:
    """Separation below r (when avoidance is on), leaving the geofence, the altitude band or focal range."""
    ids = result.drone_ids
    first = configs[ids[0]] if ids else None
    if first is not None and first.avoidance is not None:
        av = first.avoidance
        dist = d3 if av.distance == "3d" else horizontal
        for (a, b), d in zip(result.pairs, dist, strict=True):
            if d <= av.r_m:
                _violate(result, f"separation_{av.distance}_below_r", (a, b), t, float(d), True)
    for k, i in enumerate(ids):
        cfg = configs[i]
        x, y, z, f = vectors[k, 0], vectors[k, 1], vectors[k, 2], vectors[k, 6]
        if not shapely.contains_xy(cfg.fence(), x, y):
            _violate(result, "outside_geofence", (i,), t, float(shapely.Point(x, y).distance(cfg.fence())), False)
        lo, hi = cfg.limits.altitude_m
        if not lo - 1e-6 <= z <= hi + 1e-6:
            _violate(result, "outside_altitude_band", (i,), t, float(z), z > hi)
        flo, fhi = cfg.limits.focal_mm
        if not flo - 1e-6 <= f <= fhi + 1e-6:
            _violate(result, "outside_focal_range", (i,), t, float(f), f > fhi)
