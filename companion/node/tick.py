"""One control tick, without I/O: read-back state + neighbours + the operator's map -> vehicle and gimbal targets.

``ControlCore`` holds the controller configuration built from the operator's density configuration (the
region clipped to this drone's own geofence: docs/scenario.md, "Who holds what") and this drone's own
safety set, and turns each
tick's inputs into a ``TickOutput``: the velocity and yaw-rate command, the pan/tilt target and the focal
target. The controller's state is always the read-back (telemetry, gimbal attitude, camera settings); the
companion integrates pan, tilt and focal rates into *targets*, kept within a short lead of the read-back
so that a slow or stuck actuator never winds the target up.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

from shapely.geometry import Polygon

from companion.coverage.camera import CameraSpec, CameraState, footprint_corners
from companion.coverage.config import Limits
from companion.coverage.controller import Command, ControllerConfig, Neighbour, controller_step
from companion.coverage.cost import Camera, CoverageProblem, QuadratureSettings
from companion.coverage.damping import ReversalDamping
from companion.coverage.density import DensityMap
from companion.coverage.density_files import parse_density_table
from companion.coverage.errors import InputError
from companion.coverage.geometry import signed_area
from companion.coverage.view_angle import AngleReference
from companion.node.config import CompanionConfig
from mesh.messages import DEFAULT_LIMITS

#: the controller's quadrature (as the kinematic simulation's): J to ~1e-7 relative
CONTROL_QUADRATURE = QuadratureSettings(triangle_order=4, segment_order=4, density_fraction=1.0, height_fraction=1.0)
#: pan/tilt/focal targets may lead the read-back by at most this many seconds of the rate limit
TARGET_LEAD_S = 0.5
#: a gimbal axis is stuck when its read-back stays this far from the commanded target (rad) ...
STUCK_DISAGREEMENT_RAD = math.radians(1.0)
#: ... moving less than this (rad) ...
STUCK_MOTION_RAD = math.radians(0.2)
#: ... for this long (simulated s)
STUCK_AFTER_S = 2.0
#: the companion refuses read-backs beyond the mesh's own validation bounds (a receiver would drop them)
PLAUSIBLE = DEFAULT_LIMITS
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

    def implausible(self) -> str | None:
        """Why these values cannot be a real multirotor's (non-finite or absurd), or None. Bounds: the mesh's
        validation limits (``mesh.messages.Limits``), so nothing the companion acts on would be dropped
        by its neighbours."""
        lim = PLAUSIBLE
        checks = (
            ("x", self.x_m, -lim.max_coord_m, lim.max_coord_m), ("y", self.y_m, -lim.max_coord_m, lim.max_coord_m),
            ("z", self.z_m, *lim.z_range_m),
            ("vx", self.vx_m_s, -lim.max_speed_m_s, lim.max_speed_m_s),
            ("vy", self.vy_m_s, -lim.max_speed_m_s, lim.max_speed_m_s),
            ("vz", self.vz_m_s, -lim.max_speed_m_s, lim.max_speed_m_s),
            ("yaw", self.yaw_rad, -lim.max_angle_rad, lim.max_angle_rad),
            ("pan", self.pan_rad, -math.pi, math.pi), ("tilt", self.tilt_rad, -math.pi, math.pi),
            ("focal", self.focal_mm, *lim.focal_range_mm),
        )
        for name, v, lo, hi in checks:
            if not (math.isfinite(v) and lo <= v <= hi):  # NaN fails both
                return f"implausible telemetry: {name} = {v!r}"
        return None


@dataclass
class AxisWatch:
    """Notices an actuator that does not follow its commands: the read-back stays more than
    ``STUCK_DISAGREEMENT_RAD`` from the target commanded last tick and moves less than
    ``STUCK_MOTION_RAD`` for ``STUCK_AFTER_S``."""

    elapsed_s: float | None = None
    reference: float = 0.0

    def update(self, commanded: float, readback: float, dt_s: float) -> bool:
        """One tick; True once the axis counts as stuck."""
        if abs(commanded - readback) <= STUCK_DISAGREEMENT_RAD:
            self.elapsed_s = None
            return False
        if self.elapsed_s is None or abs(readback - self.reference) > STUCK_MOTION_RAD:
            self.elapsed_s, self.reference = 0.0, readback
            return False
        self.elapsed_s += dt_s
        return self.elapsed_s >= STUCK_AFTER_S


@dataclass(frozen=True)
class TickOutput:
    """The command of one tick and the actuator targets derived from it."""

    command: Command
    pan_target_rad: float
    tilt_target_rad: float
    focal_target_mm: float
    neighbours_used: tuple[tuple[int, float], ...]  # (id, age s)
    coverage_ids: tuple[int, ...] = ()  # neighbours whose footprints counted for coverage
    newly_stuck: tuple[str, ...] = ()  # gimbal axes found stuck this tick (now dropped from the free set)
    position_scale: float = 1.0  # the reversal damping this tick's position descent was scaled by


#: how long a multirotor's velocity loop takes to follow a step command (PX4 and ArduPilot defaults: a few
#: tenths of a second): the horizontal fence is commanded this far in at full speed (``commanded_fence``)
TRACKING_LAG_S = 0.2


def commanded_fence(fence: Polygon, inset_m: float) -> Polygon:
    """The fence the controller commands within: ``fence`` shrunk by ``inset_m`` (mitred corners), or the
    fence itself when shrinking leaves no single polygon.

    The geofence limit slows a drone down as it nears the fence (p + v·horizon stays inside), and the
    vehicle follows that slow-down with a lag: a drone pushed against the fence by the gradient rides a
    few centimetres past it (a 32-drone sim: 4 cm for 3 s). The inset keeps the true position inside, as
    the altitude band's margin does vertically."""
    inner = fence.buffer(-inset_m, join_style="mitre")
    if isinstance(inner, Polygon) and not inner.is_empty and inner.is_valid:
        return inner
    return fence


@functools.lru_cache(maxsize=256)
def _camera_spec(sensor_length_mm: float, sensor_width_mm: float, pixels_length: int, pixels_width: int,
                 ) -> CameraSpec:
    """A neighbour's camera, checked once per distinct camera rather than once per neighbour per tick."""
    return CameraSpec(sensor_length_mm, sensor_width_mm, pixels_length, pixels_width)


def mesh_to_controller_neighbour(n: Any, use_footprint: bool) -> Neighbour:
    """A mesh ``Neighbour`` (state + age) as the controller's ``Neighbour``. A neighbour used only for
    avoidance (stale or without liveliness) gets an empty footprint so it never counts for coverage; for
    the others the controller decides the overlap from the camera (no polygon is built for it)."""
    s = n.state
    cam = _camera_spec(s.camera.sensor_length_mm, s.camera.sensor_width_mm, s.camera.pixels_length,
                       s.camera.pixels_width)
    return Neighbour(
        id=s.drone_id, state=CameraState(s.x, s.y, s.z, s.yaw, s.pan, s.tilt, s.focal_mm), camera=cam,
        footprint=None if use_footprint else EMPTY, age_s=float(n.age_s), max_speed_m_s=float(s.speed_limit_m_s),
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
    stuck: frozenset[str] = frozenset()  # gimbal axes that stopped following commands
    _controller: ControllerConfig | None = None
    _targets: tuple[float, float, float] | None = None
    _watches: dict[str, AxisWatch] = field(default_factory=lambda: {"pan": AxisWatch(), "tilt": AxisWatch()})
    _damping: ReversalDamping = field(default_factory=ReversalDamping)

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
        self._damping = ReversalDamping()  # a new map or new view angles: a new descent, full gain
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
            avoidance=c.avoidance, geofence=commanded_fence(c.geofence, self.limits.max_speed_m_s * TRACKING_LAG_S),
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
            coords = self._controller.problem.footprint_vertices(Camera(self.camera, state))
            if 3 <= len(coords) <= 64 and signed_area(coords) != 0:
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

    def step(self, rb: ReadBack, neighbours: Sequence[Neighbour], dt_s: float,
             command_horizon_s: float | None = None) -> TickOutput:
        """One tick: the controller on the read-back, then pan/tilt/focal targets integrated from its rates.
        ``command_horizon_s``: how long the command may stand (see ``controller_step``)."""
        ctrl = self._controller
        if ctrl is None:
            raise RuntimeError("no operator map in force")
        if self._targets is None:
            self.reset_targets(rb)
        assert self._targets is not None
        newly = self._check_stuck(rb, dt_s)
        if newly:  # keep covering with what still moves
            self.stuck |= newly
            self.drivable -= newly
            self._rebuild()
            ctrl = self._controller
            assert ctrl is not None
        state = rb.camera_state()
        scale = self._damping.scale
        cmd = controller_step(state, neighbours, ctrl, dt_s, command_horizon_s, position_scale=scale)
        self._damping.update(cmd.diagnostics.descent[0:3].tolist(), dt_s)
        lim = self.limits
        pan_t, tilt_t, f_t = self._targets
        lead_angle = lim.max_gimbal_rate_rad_s * TARGET_LEAD_S
        lead_f = lim.max_zoom_rate_mm_s * TARGET_LEAD_S
        pan_t = _lead(pan_t + cmd.pan_rate_rad_s * dt_s, rb.pan_rad, lead_angle, lim.pan_rad)
        tilt_t = _lead(tilt_t + cmd.tilt_rate_rad_s * dt_s, rb.tilt_rad, lead_angle, lim.tilt_rad)
        lo, hi = self.config.focal_range_mm
        f_t = _lead(f_t + cmd.focal_rate_mm_s * dt_s, rb.focal_mm, lead_f,
                    (max(lo, lim.focal_mm[0]), min(hi, lim.focal_mm[1])))
        pan_t = rb.pan_rad if "pan" in self.stuck else pan_t  # stop asking a stuck axis to move
        tilt_t = rb.tilt_rad if "tilt" in self.stuck else tilt_t
        self._targets = (pan_t, tilt_t, f_t)
        used = tuple(sorted({(n.id, round(n.age_s, 3)) for n in neighbours
                             if n.id in cmd.diagnostics.coverage_neighbours
                             or n.id in cmd.diagnostics.avoidance_neighbours}))
        return TickOutput(cmd, pan_t, tilt_t, f_t, used, tuple(sorted(cmd.diagnostics.coverage_neighbours)),
                          tuple(sorted(newly)), scale)

    def _check_stuck(self, rb: ReadBack, dt_s: float) -> frozenset[str]:
        """Gimbal axes we drive whose read-back stopped following last tick's target."""
        assert self._targets is not None
        commanded = {"pan": (self._targets[0], rb.pan_rad), "tilt": (self._targets[1], rb.tilt_rad)}
        return frozenset(axis for axis, (target, now) in commanded.items()
                         if axis in self.free and self._watches[axis].update(target, now, dt_s))


def _lead(target: float, readback: float, lead: float, band: tuple[float, float]) -> float:
    """``target`` kept within ``lead`` of the read-back and inside ``band``."""
    t = min(max(target, readback - lead), readback + lead)
    t = min(max(t, band[0]), band[1])
    return t if math.isfinite(t) else readback
