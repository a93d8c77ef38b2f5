"""One control tick of one drone: the paper's gradient descent turned into rate commands a drone can fly.

``controller_step(own_state, neighbours, config, dt_s) -> Command`` is pure. In order:

1. **Coverage gradient** ∂J/∂χ_i from the own camera and the neighbours whose footprints overlap it
   (``CoverageProblem.drone_terms``), divided by Y: J/Y is an "effective uncovered area" in m² whatever
   Y is, so one ρ (1/s) suits the paper's Y = 1000 and a GSD-derived Y alike.
2. Optional **footprint-outside-Q penalty** (beyond the paper): w · |B_i ∖ Q| in m², same units.
3. **Collision potential** (eqs. 30–32, sign per docs/errata.md E5) on the position, from neighbours within R.
4. **Scaling** (docs/errata.md, "Descent that works"): each variable's step is measured by how far it moves the
   footprint — h = 1 for positions, z/cos²θ for angles (z at nadir; θ the far corner's off-nadir angle),
   s_f = z·L̄/(2f²) m/mm for the focal length —
   and the descent is u_k = −ρ g_k / h_k². The footprint motion ‖(u_k h_k)‖ is capped at
   ``max_footprint_step_m`` per tick; the position part is multiplied by ``position_scale``
   (``companion.coverage.damping``: halved per recent reversal, where J has a kink).
5. **View angles** (eq. 27) drive the tracked angles instead of the gradient; non-free variables stay put.
6. **Box limits** (altitude band, pan/tilt range, focal range), **rate saturation**, the **geofence**,
   the **avoidance barrier** (closing speed × horizon ≤ (d̂ − r)/2, ``avoidance``), and a final uniform
   scale-down if the barrier's correction exceeded a speed limit.

Continuous time vs the paper's iterations: one paper iteration moves a footprint ~2 m; here the footprint
moves at most ``max_footprint_step_m`` per tick and the vehicle limits bind long before that at 10 Hz, so
the paper's tens of iterations become tens of seconds of flight.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from shapely.geometry import Polygon

from companion.coverage.avoidance import (
    DistanceKind,
    NeighbourPosition,
    apply_barrier,
    potential_gradient,
    separation_vector,
)
from companion.coverage.camera import STATE_VARIABLES, CameraSpec, CameraState, rotation
from companion.coverage.config import Avoidance, ControlGains, Limits, ViewAngleTarget
from companion.coverage.cost import Camera, CoverageProblem
from companion.coverage.limits import (
    box_limited_rate,
    default_geofence,
    geofence_scale,
    limit_to_geofence,
    saturate_rates,
)
from companion.coverage.outside import outside_area_gradient
from companion.coverage.view_angle import AngleReference, tracking_rate_rad_s

FloatArray = NDArray[np.float64]

_INDEX = {name: k for k, name in enumerate(STATE_VARIABLES)}
#: the keep-inside term acts on the footprint grown by this much (m), so it is felt before B_i reaches ∂Q
KEEP_INSIDE_MARGIN_M = 2.0
_ANGLES = ("yaw", "pan", "tilt")


@dataclass(frozen=True)
class Neighbour:
    """What a drone knows of a neighbour: its camera state and sensor, how old that knowledge is (s), and
    its speed bound (m/s, horizontal; None: assume the own drone's limits).

    Whether it counts for coverage is decided from its camera (its footprint meets the own one); an empty
    ``footprint`` excludes it (a neighbour known only for avoidance). A non-empty ``footprint`` (B_j ∩ Q as
    it sent it) is informational: the gradient is computed from the camera either way."""

    id: int
    state: CameraState
    camera: CameraSpec = field(default_factory=CameraSpec)
    footprint: Polygon | None = None
    age_s: float = 0.0
    max_speed_m_s: float | None = None
    max_climb_m_s: float | None = None


@dataclass(frozen=True)
class ControllerConfig:
    """Everything one drone's controller needs besides its state and its neighbours.

    ``view_angles`` maps ``yaw``/``pan``/``tilt`` to eq. 27 references; those angles are driven by eq. 27
    alone. ``geofence`` defaults to Q grown by ``limits.geofence_margin_m``. ``keep_inside_weight`` > 0
    penalises w·|B_i ∖ Q| (m²), 0 is the paper's controller. ``avoidance_weight`` scales the eq. 31
    potential against J/Y (m²).
    """

    problem: CoverageProblem
    camera: CameraSpec
    free: frozenset[str]
    limits: Limits
    gains: ControlGains
    view_angles: Mapping[str, AngleReference] = field(default_factory=dict)
    view_angle_gain_per_s: float = 1.0
    avoidance: Avoidance | None = None
    geofence: Polygon | None = None
    keep_inside_weight: float = 0.0
    avoidance_weight: float = 1.0

    def fence(self) -> Polygon:
        """The geofence in force."""
        if self.geofence is not None:
            return self.geofence
        return default_geofence(self.problem.region, self.limits.geofence_margin_m)

    def descended(self) -> frozenset[str]:
        """The variables the gradient drives: free and not tracked by eq. 27."""
        return self.free - frozenset(self.view_angles)


def view_angle_references(target: ViewAngleTarget | None) -> dict[str, AngleReference]:
    """The eq. 27 references of a scenario's ``view_angle`` (only the tracked angles)."""
    if target is None:
        return {}
    refs: dict[str, AngleReference] = {}
    for name in _ANGLES:
        angle = getattr(target, f"{name}_rad")
        if angle is not None:
            refs[name] = AngleReference(float(angle), float(getattr(target, f"{name}_rate_rad_s")))
    return refs


@dataclass(frozen=True)
class Diagnostics:
    """Why the command is what it is.

    ``cost_share``: ∫_{B_i}(J_{S∖i} − J_S)φ, how much J would rise without this camera. ``gradient``: the
    raw ∂J/∂χ_i (per m, rad, mm). ``descent``: the scaled rates before limits. ``active_limits``: names
    of the limits that changed the command. ``coverage_neighbours``/``avoidance_neighbours``: ids used.
    """

    cost_share: float
    covered_value: float
    gradient: FloatArray
    descent: FloatArray
    active_limits: frozenset[str]
    coverage_neighbours: tuple[int, ...]
    avoidance_neighbours: tuple[int, ...]
    outside_area_m2: float = 0.0


@dataclass(frozen=True)
class Command:
    """Rates for one tick: velocity (ENU, m/s), yaw rate (dψ^r/dt = NED yaw rate), gimbal pan and tilt
    rates (rad/s), focal-length rate (mm/s)."""

    velocity_enu_m_s: tuple[float, float, float]
    yaw_rate_rad_s: float
    pan_rate_rad_s: float
    tilt_rate_rad_s: float
    focal_rate_mm_s: float
    diagnostics: Diagnostics

    def rates(self) -> FloatArray:
        """χ̇ in STATE_VARIABLES order."""
        return np.array(
            [*self.velocity_enu_m_s, self.yaw_rate_rad_s, self.pan_rate_rad_s, self.tilt_rate_rad_s,
             self.focal_rate_mm_s]
        )


def footprint_scales(state: CameraState, spec: CameraSpec) -> FloatArray:
    """h_k: metres of footprint motion per unit of each variable, shape (7,).

    Positions 1; angles z/cos²θ, θ the largest off-nadir angle of the four corner rays (capped at 80°), i.e.
    how fast the far edge moves per radian — the z at nadir of docs/errata.md, "Descent that works" (×1.13 for
    the paper's camera), but
    much more when the camera is tilted, where a fixed z would let a degree of tilt throw the far edge tens
    of metres; focal length s_f = z·L̄/(2f²) m/mm.
    """
    z = max(state.z, 1.0)
    mean_side = 0.5 * (spec.sensor_length_mm + spec.sensor_width_mm)
    s_f = z * mean_side / (2.0 * state.focal_mm**2)
    h_angle = z / math.cos(_max_off_nadir_rad(state, spec)) ** 2
    return np.array([1.0, 1.0, 1.0, h_angle, h_angle, h_angle, max(s_f, 1e-6)])


def _max_off_nadir_rad(state: CameraState, spec: CameraSpec) -> float:
    half_w, half_l = spec.sensor_width_mm / 2, spec.sensor_length_mm / 2
    corners = np.array([[sx * half_w, sy * half_l, state.focal_mm] for sx in (-1, 1) for sy in (-1, 1)])
    directions = corners @ rotation(state.yaw_rad, state.pan_rad, state.tilt_rad)  # rows: Rᵀ c, world frame
    cos_off = -directions[:, 2] / np.linalg.norm(directions, axis=1)  # angle from straight down
    return min(float(np.arccos(np.clip(cos_off.min(), -1.0, 1.0))), math.radians(80.0))


def controller_step(
    own_state: CameraState, neighbours: Sequence[Neighbour], config: ControllerConfig, dt_s: float,
    command_horizon_s: float | None = None, position_scale: float = 1.0,
) -> Command:
    """The command for one tick of length ``dt_s`` (s). Pure: same inputs, same command.

    ``command_horizon_s`` (s, default ``dt_s``) is how long this command may stand before the next one
    replaces it, counted from the moment ``own_state`` was measured. The geofence and the separation
    barrier keep their bounds over it (plus the response time), so a caller whose ticks run late or whose
    telemetry is old passes a longer one and gets a more cautious command.

    ``position_scale`` (in (0, 1]) multiplies the position part of the descent before every limit
    (``companion.coverage.damping.ReversalDamping`` chooses it from the reversals it has seen).
    """
    if not dt_s > 0:
        raise ValueError(f"dt must be positive, got {dt_s!r}")
    horizon_s = dt_s if command_horizon_s is None else max(command_horizon_s, dt_s)
    if not math.isfinite(horizon_s):
        raise ValueError(f"the command horizon must be finite, got {command_horizon_s!r}")
    if not 0.0 < position_scale <= 1.0:
        raise ValueError(f"the position scale must be in (0, 1], got {position_scale!r}")
    problem, limits, gains = config.problem, config.limits, config.gains
    own_camera = Camera(config.camera, own_state)
    active: set[str] = set()

    # 1. coverage gradient from overlapping neighbours only (drone_terms finds which overlap, from the cameras)
    candidates = [n for n in neighbours if n.footprint is None or not n.footprint.is_empty]
    terms = problem.drone_terms(own_camera, [Camera(n.camera, n.state) for n in candidates])
    coverage_nbrs = [candidates[k] for k in terms.neighbours_used]
    grad = terms.gradient / problem.baseline
    descended = config.descended()
    mask = np.array([name in descended for name in STATE_VARIABLES])

    # 2. footprint outside Q (grown by a margin so the term is felt before B_i reaches ∂Q)
    outside, outside_grad = 0.0, np.zeros(7)
    if config.keep_inside_weight > 0:
        outside, outside_grad = outside_area_gradient(
            config.camera, own_state, problem.region, mask, KEEP_INSIDE_MARGIN_M
        )
        grad = grad + config.keep_inside_weight * outside_grad

    # 3. collision potential, neighbours within R
    avoid_ids: list[int] = []
    if config.avoidance is not None:
        av = config.avoidance
        near = []
        for n in neighbours:
            d = float(np.linalg.norm(separation_vector(own_state.position, n.state.position, _kind(av))))
            if d < av.R_m:
                near.append(n.state.position)
                avoid_ids.append(n.id)
        grad = grad.copy()
        repulsion = potential_gradient(own_state.position, near, av.r_m, av.R_m, _kind(av))
        grad[0:3] += config.avoidance_weight * repulsion

    # 4. scaled descent with the footprint-motion cap
    h = footprint_scales(own_state, config.camera)
    descent = np.where(mask, -gains.rho * grad / h**2, 0.0)
    footprint_speed = float(np.linalg.norm(descent * h))
    cap = gains.max_footprint_step_m / dt_s
    if footprint_speed > cap:
        descent *= cap / footprint_speed
        active.add("footprint_step")
    if position_scale < 1.0:
        descent[0:3] *= position_scale
        active.add("reversal_damping")
    rates = descent.copy()

    # 5. view angles (eq. 27) replace the gradient on the tracked angles
    for name, ref in config.view_angles.items():
        k = _INDEX[name]
        rates[k] = tracking_rate_rad_s(own_state.as_vector()[k], ref, config.view_angle_gain_per_s)

    # 6. box limits, saturation, geofence, barrier
    chi = own_state.as_vector()
    for name, band in (("z", limits.altitude_m), ("pan", limits.pan_rad), ("tilt", limits.tilt_rad),
                       ("focal", limits.focal_mm)):
        k = _INDEX[name]
        if rates[k] == 0.0 and band[0] <= chi[k] <= band[1]:
            continue
        rates[k], limited = box_limited_rate(float(chi[k]), float(rates[k]), band, dt_s)
        if limited:
            active.add(f"{name}_range")
    rates, saturated = saturate_rates(rates, limits)
    active |= saturated
    if config.keep_inside_weight > 0 and np.any(outside_grad):
        rates = _keep_inside(rates, outside, outside_grad, h, dt_s, limits, active)

    fence = config.fence()
    horizon = horizon_s + gains.response_time_s
    rates[0:2], fenced = limit_to_geofence(chi[0:2], rates[0:2], fence, horizon)
    if fenced:
        active.add("geofence")

    if config.avoidance is not None and neighbours:
        positions = [
            NeighbourPosition(n.state.position, n.age_s, _neighbour_speed(n, limits, _kind(config.avoidance)))
            for n in neighbours
        ]
        v, barred = apply_barrier(
            rates[0:3], own_state.position, positions, config.avoidance.r_m, _kind(config.avoidance), horizon_s,
            gains.response_time_s,
        )
        if barred:
            active.add("barrier")
            # the barrier's correction may exceed a speed limit: scale the whole velocity down (keeps it)
            speed = math.hypot(v[0], v[1])
            scale = min(1.0, limits.max_speed_m_s / speed if speed > 0 else 1.0,
                        limits.max_climb_m_s / abs(v[2]) if v[2] != 0 else 1.0)
            v = v * scale
            # shorten uniformly, never redirect, so the barrier still holds
            v = v * geofence_scale(chi[0:2], v[0:2], fence, horizon)
            rates[0:3] = v

    rates = np.where(np.isfinite(rates), rates, 0.0)
    diagnostics = Diagnostics(
        cost_share=terms.marginal_value,
        covered_value=terms.covered_value,
        gradient=terms.gradient.copy(),
        descent=descent,
        active_limits=frozenset(active),
        coverage_neighbours=tuple(n.id for n in coverage_nbrs),
        avoidance_neighbours=tuple(avoid_ids),
        outside_area_m2=outside,
    )
    return Command(
        (float(rates[0]), float(rates[1]), float(rates[2])),
        float(rates[3]),
        float(rates[4]),
        float(rates[5]),
        float(rates[6]),
        diagnostics,
    )


def _keep_inside(
    rates: FloatArray, outside_m2: float, outside_grad: FloatArray, h: FloatArray, dt_s: float, limits: Limits,
    active: set[str],
) -> FloatArray:
    """Constrain the rates so that, to first order, the (margin-grown) area outside Q halves each tick when
    positive and never grows: project out the excess along its gradient (in the footprint metric), then
    scale down uniformly to the rate limits (which keeps the change non-positive)."""
    allowed = -0.5 * outside_m2 / dt_s  # m²/s
    change = float(outside_grad @ rates)
    if change <= allowed:
        return rates
    direction = outside_grad / h**2
    denom = float(outside_grad @ direction)
    if denom <= 0:
        return rates
    rates = rates - (change - allowed) / denom * direction
    limited, _ = saturate_rates(rates, limits)
    ratios = [abs(limited[k] / rates[k]) for k in range(7) if rates[k] != 0 and limited[k] != rates[k]]
    if ratios:
        rates = rates * min(ratios)
    active.add("keep_inside")
    return rates


def _neighbour_speed(n: Neighbour, own_limits: Limits, kind: DistanceKind) -> float:
    """How fast the neighbour may move in the barrier's distance (m/s)."""
    speed = n.max_speed_m_s if n.max_speed_m_s is not None else own_limits.max_speed_m_s
    if kind == "horizontal":
        return speed
    climb = n.max_climb_m_s if n.max_climb_m_s is not None else own_limits.max_climb_m_s
    return math.hypot(speed, climb)


def _kind(avoidance: Avoidance) -> DistanceKind:
    return "3d" if avoidance.distance == "3d" else "horizontal"
