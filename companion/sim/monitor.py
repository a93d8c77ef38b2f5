"""What ``ptzcov sim`` measures from the vehicles' ground truth: coverage, separations, invariants.

Each sample reads every vehicle's true state from the vehicle model's control interface, turns it into the
paper's state (position, heading = ψ, pan/tilt from the true gimbal attitude, focal length) and computes
the area coverage of the AOI with the engine; the density-weighted coverage is sampled once a (simulated)
second. Invariants are checked on every sample: separation below r (when avoidance is on), leaving the
geofence, leaving the altitude band while in control, and setpoint gaps over 0.5 s while the vehicle is in
OFFBOARD/GUIDED (from the vehicle's own time since the last setpoint), and, while the companion commands
the vehicle in OFFBOARD/GUIDED, horizontal speed, climb rate and yaw rate above the drone's limits (with
``RATE_TOLERANCE``: the vehicle's own tracking overshoot is not the companion's violation).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import shapely
from shapely.geometry import Polygon

from companion.coverage.avoidance import pair_distances
from companion.coverage.camera import CameraState
from companion.coverage.cost import Camera
from companion.coverage.coverage_rate import area_coverage
from companion.coverage.limits import default_geofence
from companion.coverage.scenario import Scenario
from companion.sim.kinematic import SimResult, Violation
from gimbal.mapping import paper_angles

#: a setpoint gap over this is a safety violation (docs/architecture.md, "One control tick")
GAP_VIOLATION_S = 0.5
#: a measured speed or rate is a violation above limit × (1 + relative) + absolute (m/s or rad/s)
RATE_TOLERANCE = (0.1, 0.5)
YAW_RATE_TOLERANCE_RAD_S = 0.1


#: the truth fields the monitor reads (``ControlClient.truths(MONITOR_TRUTH_FIELDS)``: one instant for all)
MONITOR_TRUTH_FIELDS = ("t", "x", "y", "z", "vx", "vy", "vz", "yaw_rad", "gimbal_q_vehicle", "focal_mm", "landed",
                        "behaviour", "setpoint_age_s", "max_setpoint_gap_s")


def truth_state(truth: Mapping[str, Any]) -> CameraState:
    """The paper's state of one vehicle from its truth record (gimbal q is in the vehicle frame)."""
    heading = float(truth["yaw_rad"])
    q = tuple(float(v) for v in truth["gimbal_q_vehicle"])
    yaw, pan, tilt = paper_angles(heading, (q[0], q[1], q[2], q[3]), False)
    return CameraState(float(truth["x"]), float(truth["y"]), float(truth["z"]), yaw, pan, tilt,
                       float(truth["focal_mm"]))


@dataclass
class DroneTrack:
    """Per-drone measurements: largest setpoint gap seen while in control, last truth."""

    max_gap_s: float = 0.0
    last: dict[str, Any] = field(default_factory=dict)


class Monitor:
    """Accumulates samples into a ``SimResult`` (the kinematic simulation's result type, so the summary and
    figures code is shared) and records violations."""

    def __init__(self, scenario: Scenario) -> None:
        self.scenario = scenario
        self.ids = tuple(d.id for d in scenario.drones)
        self.result = SimResult(scenario, scenario.control.rate_hz, self.ids)
        self.tracks = {i: DroneTrack() for i in self.ids}
        self.fences = {d.id: default_geofence(scenario.region, d.limits.geofence_margin_m) for d in scenario.drones}
        self._aoi = scenario.area_of_interest
        self._problem = scenario.problem
        self._next_weighted = 0.0

    def set_scenario(self, scenario: Scenario) -> None:
        """The operator changed the map: coverage is measured against the new AOI from now on."""
        self.scenario = scenario
        self._aoi = scenario.area_of_interest
        self._problem = scenario.problem
        self.result.scenario = scenario

    def sample(self, t_s: float, truths: Mapping[int, Mapping[str, Any]], in_control: Mapping[int, bool]) -> float:
        """Add one sample; returns the area coverage."""
        states = {i: truth_state(truths[i]) for i in self.ids}
        specs = {d.id: d.camera for d in self.scenario.drones}
        fps = {i: self._problem.footprint(Camera(specs[i], s)) for i, s in states.items()}
        area = area_coverage(self._aoi, fps.values())
        vec = np.array([states[i].as_vector() for i in self.ids])
        r = self.result
        r.times_s.append(t_s)
        r.states.append(vec)
        r.area_coverage.append(area)
        h, d3 = pair_distances(vec)
        r.pair_horizontal_m.append(h)
        r.pair_3d_m.append(d3)
        r.steps = len(r.times_s)
        if t_s + 1e-9 >= self._next_weighted:
            r.coverage_rows.append((t_s, area, self._weighted(fps.values())))
            self._next_weighted = t_s + 1.0
        self._check(t_s, truths, states, h, d3, in_control)
        return area

    def _violate(self, kind: str, drones: tuple[int, ...], t: float, value: float, lower_is_worse: bool) -> None:
        key = (kind, drones)
        v = self.result.violations.get(key)
        if v is None:
            self.result.violations[key] = Violation(kind, drones, t, value)
        else:
            v.ticks += 1
            v.worst = min(v.worst, value) if lower_is_worse else max(v.worst, value)

    def _check(self, t: float, truths: Mapping[int, Mapping[str, Any]], states: Mapping[int, CameraState],
               h: Any, d3: Any, in_control: Mapping[int, bool]) -> None:
        av = self.scenario.avoidance
        if av is not None:
            dist = d3 if av.distance == "3d" else h
            for (a, b), d in zip(self.result.pairs, dist, strict=True):
                airborne = not truths[a].get("landed", False) and not truths[b].get("landed", False)
                if airborne and d <= av.r_m:
                    self._violate(f"separation_{av.distance}_below_r", (a, b), t, float(d), True)
        for d in self.scenario.drones:
            i, tr, s = d.id, truths[d.id], states[d.id]
            fence = self.fences[i]
            if not shapely.contains_xy(fence, s.x, s.y):
                self._violate("outside_geofence", (i,), t, float(shapely.Point(s.x, s.y).distance(fence)), False)
            if in_control.get(i, False):
                lo, hi = d.limits.altitude_m
                if not lo - 0.5 <= s.z <= hi + 0.5:
                    self._violate("outside_altitude_band", (i,), t, float(s.z), s.z > hi)
            age = tr.get("setpoint_age_s")
            if tr.get("behaviour") == "offboard" and age is not None and math.isfinite(float(age)):
                track = self.tracks[i]
                gap = float(tr.get("max_setpoint_gap_s", age))  # a vehicle model that records gaps is preferred
                track.max_gap_s = max(track.max_gap_s, gap)
                if gap > GAP_VIOLATION_S:
                    self._violate("setpoint_gap_over_0.5s", (i,), t, gap, False)
            if in_control.get(i, False) and tr.get("behaviour") == "offboard":
                self._check_rates(t, i, d.limits, tr, self.tracks[i].last)
            self.tracks[i].last = dict(tr)

    def _check_rates(self, t: float, i: int, limits: Any, tr: Mapping[str, Any], prev: Mapping[str, Any]) -> None:
        rel, absolute = RATE_TOLERANCE
        speed = math.hypot(float(tr.get("vx", 0.0)), float(tr.get("vy", 0.0)))
        if speed > limits.max_speed_m_s * (1 + rel) + absolute:
            self._violate("speed_over_limit", (i,), t, speed, False)
        climb = abs(float(tr.get("vz", 0.0)))
        if climb > limits.max_climb_m_s * (1 + rel) + absolute:
            self._violate("climb_rate_over_limit", (i,), t, climb, False)
        if prev.get("behaviour") == "offboard" and "t" in prev and "t" in tr:
            dt = float(tr["t"]) - float(prev["t"])
            if dt > 1e-3:
                dyaw = math.remainder(float(tr["yaw_rad"]) - float(prev["yaw_rad"]), math.tau)
                rate = abs(dyaw) / dt
                if rate > limits.max_yaw_rate_rad_s * (1 + rel) + YAW_RATE_TOLERANCE_RAD_S:
                    self._violate("yaw_rate_over_limit", (i,), t, rate, False)

    def finish(self) -> None:
        """Force a final weighted-coverage row at the last sample (the summary's final coverage)."""
        r = self.result
        if r.times_s and (not r.coverage_rows or r.coverage_rows[-1][0] < r.times_s[-1]):
            r.coverage_rows.append((r.times_s[-1], r.area_coverage[-1], self._weighted(self.footprints().values())))

    def _weighted(self, footprints: Iterable[Polygon]) -> float:
        """Density-weighted coverage: ∫ φ over the union of the footprints / ∫_Q φ (the same number as the
        sum of the drones' covered masses, without their cells and gradients)."""
        mass = self._problem.density_mass
        return self._problem.covered_mass(list(footprints)) / mass if mass > 0 else 0.0

    def footprints(self) -> dict[int, Polygon]:
        """Footprints of the last sample."""
        states = self.result.states_at(-1)
        specs = {d.id: d.camera for d in self.scenario.drones}
        return {i: self._problem.footprint(Camera(specs[i], s)) for i, s in states.items()}
