"""One control tick, without I/O: read-back state + neighbours + the operator's map -> vehicle and gimbal targets.

``ControlCore`` holds the controller configuration built from the operator's density configuration (the
region clipped to this drone's own geofence, DESIGN §4) and this drone's own safety set, and turns each
tick's inputs into a ``TickOutput``: the velocity and yaw-rate command, the pan/tilt target and the focal
target. The controller's state is always the read-back (telemetry, gimbal attitude, camera settings); the
companion integrates pan, tilt and focal rates into *targets*, kept within a short lead of the read-back
so that a slow or stuck actuator never winds the target up.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

from shapely.geometry import Polygon

from companion.coverage.camera import CameraSpec, CameraState, footprint_corners
from companion.coverage.config import Limits
from companion.coverage.controller import Command, ControllerConfig, Neighbour, controller_step
from companion.coverage.cost import Camera, CoverageProblem, QuadratureSettings
from companion.coverage.density import DensityMap
from companion.coverage.density_files import parse_density_table
from companion.coverage.errors import InputError
from companion.coverage.view_angle import AngleReference
from companion.node.config import CompanionConfig

#: the controller's quadrature (as the kinematic simulation's): J to ~1e-7 relative
CONTROL_QUADRATURE = QuadratureSettings(triangle_order=4, segment_order=4, density_fraction=1.0, height_fraction=1.0)
#: pan/tilt/focal targets may lead the read-back by at most this many seconds of the rate limit
TARGET_LEAD_S = 0.5
EMPTY = Polygon()


@dataclass(frozen=True)
class OperatorMap:
    """The operator's "where to look", parsed and clipped: region Q ∩ geofence, density, Y, AOI, target."""

    version: tuple[int, int]
    region: Polygon
    density: DensityMap
    baseline_m2_per_px: float
    aoi_threshold: float
    target_coverage: float | None
    density_table: Mapping[str, Any]
    region_ring: tuple[tuple[float, float], ...]


class MapRefused(InputError):
    """The operator's density configuration cannot be used (the previous one stays in force)."""


def parse_operator_map(msg: Any, geofence: Polygon, origin: tuple[float, float, float]) -> OperatorMap:
    """A mesh DensityConfig -> OperatorMap; raises MapRefused (naming the field) if it cannot be used."""
    source = f"density configuration {tuple(msg.version)}"
    try:
        density = parse_density_table(dict(msg.density), source, "density", origin)
    except InputError as exc:
        raise MapRefused(source, exc.key, exc.message) from None
    region = Polygon(msg.region)
    if not region.is_valid or region.area <= 0:
        raise MapRefused(source, "region", "is not a simple polygon with positive area")
    clipped = region.intersection(geofence)
    if clipped.is_empty or clipped.area <= 0 or not isinstance(clipped, Polygon):
        raise MapRefused(source, "region", "does not overlap this drone's geofence in one piece")
    baseline = msg.baseline if msg.baseline is not None else (msg.gsd_cm / 100.0) ** 2
    return OperatorMap(
        version=tuple(msg.version), region=clipped, density=density, baseline_m2_per_px=float(baseline),
        aoi_threshold=float(msg.aoi_threshold), target_coverage=msg.target_coverage,
        density_table=dict(msg.density), region_ring=tuple(tuple(p) for p in msg.region),
    )


@dataclass(frozen=True)
class ReadBack:
    """What the vehicle says it is doing now (swarm frame, SI; focal in mm)."""

    x_m: float
    y_m: float
    z_m: float
    vx_m_s: float
    vy_m_s: float
    vz_m_s: float
    yaw_rad: float
    pan_rad: float
    tilt_rad: float
    focal_mm: float

    def camera_state(self) -> CameraState:
        return CameraState(self.x_m, self.y_m, self.z_m, self.yaw_rad, self.pan_rad, self.tilt_rad, self.focal_mm)


@dataclass(frozen=True)
class TickOutput:
    """The command of one tick and the actuator targets derived from it."""

    command: Command
    pan_target_rad: float
    tilt_target_rad: float
    focal_target_mm: float
    neighbours_used: tuple[tuple[int, float], ...]  # (id, age s)


def mesh_to_controller_neighbour(n: Any, use_footprint: bool) -> Neighbour:
    """A mesh ``Neighbour`` (state + age) as the controller's ``Neighbour``. A neighbour used only for
    avoidance (stale or without liveliness) gets an empty footprint so it never counts for coverage."""
    s = n.state
    cam = CameraSpec(s.camera.sensor_length_mm, s.camera.sensor_width_mm, s.camera.pixels_length,
                     s.camera.pixels_width)
    fp = Polygon(s.footprint) if use_footprint else EMPTY
    return Neighbour(
        id=s.drone_id, state=CameraState(s.x, s.y, s.z, s.yaw, s.pan, s.tilt, s.focal_mm), camera=cam,
        footprint=fp, age_s=float(n.age_s), max_speed_m_s=float(s.speed_limit_m_s),
    )


@dataclass
class ControlCore:
    """This drone's controller and actuator targets. ``set_map``/``set_view_angles`` swap the configuration."""

    config: CompanionConfig
    camera: CameraSpec
    drivable: frozenset[str]
    limits: Limits
    operator_map: OperatorMap | None = None
    view_angles: dict[str, AngleReference] = field(default_factory=dict)
    view_angle_gain_per_s: float | None = None
    _controller: ControllerConfig | None = None
    _targets: tuple[float, float, float] | None = None

    @property
    def free(self) -> frozenset[str]:
        """Variables the gradient may drive: configured free ∩ what the hardware can move."""
        return self.config.free & self.drivable

    def set_map(self, m: OperatorMap) -> None:
        self.operator_map = m
        self._rebuild()

    def set_view_angles(self, refs: Mapping[str, AngleReference], gain_per_s: float | None) -> None:
        self.view_angles = {k: v for k, v in refs.items() if k in self.drivable}
        self.view_angle_gain_per_s = gain_per_s
        self._rebuild()

    def _rebuild(self) -> None:
        m = self.operator_map
        if m is None:
            self._controller = None
            return
        c = self.config
        problem = CoverageProblem(m.region, m.density, m.baseline_m2_per_px, quadrature=CONTROL_QUADRATURE)
        # the vehicle follows a climb command with a lag: keep the commanded band inside the configured one
        # by what it travels in that time, so the true altitude stays within the configured band
        lo, hi = self.limits.altitude_m
        margin = min(self.limits.max_climb_m_s * c.gains.response_time_s, 0.25 * (hi - lo))
        limits = replace(self.limits, altitude_m=(lo + margin, hi - margin))
        self._controller = ControllerConfig(
            problem=problem, camera=self.camera, free=self.free, limits=limits, gains=c.gains,
            view_angles=dict(self.view_angles),
            view_angle_gain_per_s=self.view_angle_gain_per_s or c.gains.view_angle_gain_per_s,
            avoidance=c.avoidance, geofence=c.geofence,
            keep_inside_weight=1.0 if c.keep_footprints_inside else 0.0,
        )

    @property
    def ready(self) -> bool:
        """A map is in force: the controller can run."""
        return self._controller is not None

    @property
    def controller(self) -> ControllerConfig | None:
        return self._controller

    def footprint(self, state: CameraState) -> list[tuple[float, float]]:
        """The footprint to publish: B_i ∩ Q, else the unclipped ground footprint, else a 1 m square under
        the drone (the mesh needs a polygon; a neighbour then still knows where we are)."""
        if self._controller is not None:
            fp = self._controller.problem.footprint(Camera(self.camera, state))
            if isinstance(fp, Polygon) and not fp.is_empty and fp.area > 0:
                coords = [(float(x), float(y)) for x, y in list(fp.exterior.coords)[:-1]]
                if 3 <= len(coords) <= 64:
                    return coords
        corners = footprint_corners(self.camera, state)
        if corners is not None:
            poly = Polygon(corners[:, :2])
            if poly.is_valid and poly.area > 0:
                return [(float(x), float(y)) for x, y in corners[:, :2]]
        x, y = state.x, state.y
        return [(x - 0.5, y - 0.5), (x + 0.5, y - 0.5), (x + 0.5, y + 0.5), (x - 0.5, y + 0.5)]

    def reset_targets(self, rb: ReadBack) -> None:
        """Start integrating targets from the read-back (on taking control)."""
        self._targets = (rb.pan_rad, rb.tilt_rad, rb.focal_mm)

    def step(self, rb: ReadBack, neighbours: Sequence[Neighbour], dt_s: float) -> TickOutput:
        """One tick: the controller on the read-back, then pan/tilt/focal targets integrated from its rates."""
        ctrl = self._controller
        if ctrl is None:
            raise RuntimeError("no operator map in force")
        state = rb.camera_state()
        cmd = controller_step(state, neighbours, ctrl, dt_s)
        if self._targets is None:
            self.reset_targets(rb)
        assert self._targets is not None
        lim = self.limits
        pan_t, tilt_t, f_t = self._targets
        lead_angle = lim.max_gimbal_rate_rad_s * TARGET_LEAD_S
        lead_f = lim.max_zoom_rate_mm_s * TARGET_LEAD_S
        pan_t = _lead(pan_t + cmd.pan_rate_rad_s * dt_s, rb.pan_rad, lead_angle, lim.pan_rad)
        tilt_t = _lead(tilt_t + cmd.tilt_rate_rad_s * dt_s, rb.tilt_rad, lead_angle, lim.tilt_rad)
        lo, hi = self.config.focal_range_mm
        f_t = _lead(f_t + cmd.focal_rate_mm_s * dt_s, rb.focal_mm, lead_f,
                    (max(lo, lim.focal_mm[0]), min(hi, lim.focal_mm[1])))
        self._targets = (pan_t, tilt_t, f_t)
        used = tuple(sorted({(n.id, round(n.age_s, 3)) for n in neighbours
                             if n.id in cmd.diagnostics.coverage_neighbours
                             or n.id in cmd.diagnostics.avoidance_neighbours}))
        return TickOutput(cmd, pan_t, tilt_t, f_t, used)


def _lead(target: float, readback: float, lead: float, band: tuple[float, float]) -> float:
    """``target`` kept within ``lead`` of the read-back and inside ``band``."""
    t = min(max(target, readback - lead), readback + lead)
    t = min(max(t, band[0]), band[1])
    return t if math.isfinite(t) else readback
