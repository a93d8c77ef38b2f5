"""Mesh message types: frozen dataclasses, compact msgpack encoding, validation.

Every message is a msgpack map with short string keys (the full schema is in docs/mesh.md):

    v     schema version (int, currently 1)         k     kind: state|status|ack|density|view_angle|cmd
    boot  sender boot id (uint64; for operator messages: the operator epoch)
    seq   sequence number (uint63; for operator messages: the operator counter)
    t     time, seconds since the Unix epoch on the sender's Zenoh HLC (or a GPS-disciplined clock)

Constructing a message validates it (``InvalidMessage`` on failure, with a ``reason`` from
``REASONS``), so the sender cannot emit what a receiver would drop, and ``decode`` returns only
messages that passed the same checks. Operator messages (``DensityConfig``, ``ViewAngleConfig``,
``Command``) travel inside a signed envelope; see ``mesh.signing``. Never pickle.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar

import msgpack
from shapely.geometry import Polygon

SCHEMA_VERSION = 1

# Reasons a message is dropped; DropCounters counts by these names.
REASONS = (
    "too_large",  # over the size cap before decoding
    "malformed",  # not msgpack / not a map / missing or mistyped field
    "schema_version",  # unknown schema version
    "unknown_kind",  # kind tag not one we know, or not the kind the key carries
    "non_finite",  # NaN or infinity
    "out_of_range",  # a number outside its physical range
    "bad_polygon",  # footprint/region: too few/many vertices, self-intersecting, zero area, too large
    "key_mismatch",  # sender id in the payload differs from the id in the key
    "wrong_swarm",  # key of another swarm
    "bad_key",  # key not in the key space
    "replay",  # sequence not moving forward within the sender's boot id
    "old_boot",  # a boot id the sender has already left
    "future_timestamp",  # timestamp too far ahead of our clock
    "bad_signature",  # operator message with a missing or wrong signature
    "stale_version",  # operator (epoch, counter) not newer than the one held
    "stale_command",  # operator command older than the accepted age
    "origin_mismatch",  # operator's geodetic origin differs from the drone's own
    "not_for_us",  # command/view angle addressed to another drone on our key (forged routing); an ack from
    #                a drone the command did not address
    "table_full",  # neighbour table at its bound
    "app_queue_full",  # application did not drain its event queue
)


class InvalidMessage(ValueError):
    """A message failed validation. ``reason`` is one of ``REASONS``."""

    def __init__(self, reason: str, detail: str = "") -> None:
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason = reason
        self.detail = detail


@dataclass(frozen=True)
class Limits:
    """Validation bounds. Defaults suit a swarm of multirotors over a few km²."""

    max_coord_m: float = 100_000.0  # |x|, |y| in the swarm frame
    z_range_m: tuple[float, float] = (-1_000.0, 10_000.0)
    max_angle_rad: float = 4 * math.pi  # |yaw|; pan and tilt are limited to ±π
    focal_range_mm: tuple[float, float] = (0.01, 5_000.0)
    max_speed_m_s: float = 200.0  # any velocity component and the speed limit
    max_vertices: int = 64  # footprint and region polygons
    max_footprint_extent_m: float = 50_000.0  # bounding-box diagonal of a footprint
    max_region_extent_m: float = 200_000.0
    max_state_bytes: int = 4_096
    max_status_bytes: int = 2_048
    max_config_bytes: int = 32_768  # density config incl. its density description
    max_command_bytes: int = 1_024
    max_density_nodes: int = 4_096  # values in the density description
    max_density_depth: int = 8
    max_string: int = 256


DEFAULT_LIMITS = Limits()


# ------------------------------------------------------------------------------------ checks
def _num(name: str, v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise InvalidMessage("malformed", f"{name} is not a number")
    f = float(v)
    if not math.isfinite(f):
        raise InvalidMessage("non_finite", name)
    return f


def _rng(name: str, v: Any, lo: float, hi: float) -> float:
    if type(v) is float and lo <= v <= hi:  # the hot path; NaN fails the comparison
        return v
    f = _num(name, v)
    if not lo <= f <= hi:
        raise InvalidMessage("out_of_range", f"{name}={f} not in [{lo}, {hi}]")
    return f


def _int(name: str, v: Any, lo: int, hi: int) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        raise InvalidMessage("malformed", f"{name} is not an int")
    if not lo <= v <= hi:
        raise InvalidMessage("out_of_range", f"{name}={v} not in [{lo}, {hi}]")
    return v


def _str(name: str, v: Any, max_len: int) -> str:
    if not isinstance(v, str):
        raise InvalidMessage("malformed", f"{name} is not a string")
    if len(v) > max_len:
        raise InvalidMessage("out_of_range", f"{name} longer than {max_len}")
    return v


def _opt(name: str, v: Any, lo: float, hi: float) -> float | None:
    return None if v is None else _rng(name, v, lo, hi)


U64 = (1 << 64) - 1
U63 = (1 << 63) - 1


def _polygon(name: str, pts: Any, lim: Limits, max_extent: float) -> tuple[tuple[float, float], ...]:
    if not isinstance(pts, list | tuple):
        raise InvalidMessage("malformed", f"{name} is not a list")
    out: list[tuple[float, float]] = []
    c = lim.max_coord_m
    for p in pts:
        if not isinstance(p, list | tuple) or len(p) != 2:
            raise InvalidMessage("malformed", f"{name} vertex is not [x, y]")
        x, y = p
        if not (type(x) is float and type(y) is float and -c <= x <= c and -c <= y <= c):  # hot path first
            x, y = _rng(f"{name}.x", x, -c, c), _rng(f"{name}.y", y, -c, c)
        out.append((x, y))
    if len(out) >= 2 and out[0] == out[-1]:
        out.pop()  # accept an explicitly closed ring
    if not 3 <= len(out) <= lim.max_vertices:
        raise InvalidMessage("bad_polygon", f"{name} has {len(out)} vertices (3..{lim.max_vertices})")
    if strictly_convex(out):  # the usual footprint: O(n), and convex implies simple
        ok = True
    elif len(out) <= FAST_POLYGON_MAX:
        ok = simple_polygon(out)  # ~4x cheaper than shapely for a 4-6-vertex ring
    else:
        poly = Polygon(out)
        ok = poly.is_valid and poly.area > 0.0
    if not ok:
        raise InvalidMessage("bad_polygon", f"{name} is not a simple polygon with positive area")
    xs, ys = [p[0] for p in out], [p[1] for p in out]
    x0, y0, x1, y1 = min(xs), min(ys), max(xs), max(ys)
    if math.hypot(x1 - x0, y1 - y0) > max_extent:
        raise InvalidMessage("bad_polygon", f"{name} extent over {max_extent} m")
    return tuple(out)


def strictly_convex(pts: Sequence[tuple[float, float]]) -> bool:
    """True if the ring `pts` (not closed) turns the same way, never straight, at every vertex, and winds
    once (turning angles summing to ±2π, which rules out star shapes): then it is simple with positive
    area. False says nothing (a non-convex ring may still be simple). O(n)."""
    n = len(pts)
    total = 0.0
    sign = 0.0
    for i in range(n):
        ax, ay = pts[i - 1]
        bx, by = pts[i]
        cx, cy = pts[(i + 1) % n]
        ux, uy, vx, vy = bx - ax, by - ay, cx - bx, cy - by
        cross = ux * vy - uy * vx
        if cross == 0.0 or cross * sign < 0.0:
            return False
        sign = cross
        total += math.atan2(cross, ux * vx + uy * vy)
    return abs(abs(total) - 2.0 * math.pi) < 1e-6


FAST_POLYGON_MAX = 6


def _orient(a: tuple[float, float], b: tuple[float, float], c: tuple[float, float]) -> float:
    return (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])


def _on_segment(a: tuple[float, float], b: tuple[float, float], p: tuple[float, float]) -> bool:
    return min(a[0], b[0]) <= p[0] <= max(a[0], b[0]) and min(a[1], b[1]) <= p[1] <= max(a[1], b[1])


def _segments_meet(p1: tuple[float, float], p2: tuple[float, float], q1: tuple[float, float],
                   q2: tuple[float, float]) -> bool:
    d1, d2 = _orient(q1, q2, p1), _orient(q1, q2, p2)
    d3, d4 = _orient(p1, p2, q1), _orient(p1, p2, q2)
    if ((d1 > 0 > d2) or (d1 < 0 < d2)) and ((d3 > 0 > d4) or (d3 < 0 < d4)):
        return True
    return ((d1 == 0 and _on_segment(q1, q2, p1)) or (d2 == 0 and _on_segment(q1, q2, p2))
            or (d3 == 0 and _on_segment(p1, p2, q1)) or (d4 == 0 and _on_segment(p1, p2, q2)))


def simple_polygon(pts: Sequence[tuple[float, float]]) -> bool:
    """True if the ring `pts` (not closed, >= 3 vertices) is simple with positive area: no repeated
    consecutive vertex, no spike back along an edge, no two non-adjacent edges meeting. O(n²)."""
    n = len(pts)
    area2 = 0.0
    for i in range(n):
        a, b = pts[i], pts[(i + 1) % n]
        if a == b:
            return False
        area2 += a[0] * b[1] - b[0] * a[1]
    if area2 == 0.0:
        return False
    for i in range(n):
        a, b, c = pts[i - 1], pts[i], pts[(i + 1) % n]
        # collinear turn back at b: the two edges overlap
        if _orient(a, b, c) == 0 and (a[0] - b[0]) * (c[0] - b[0]) + (a[1] - b[1]) * (c[1] - b[1]) > 0:
            return False
    for i in range(n):
        p1, p2 = pts[i], pts[(i + 1) % n]
        for j in range(i + 2, n):
            if i == 0 and j == n - 1:
                continue  # adjacent through the closing edge
            if _segments_meet(p1, p2, pts[j], pts[(j + 1) % n]):
                return False
    return True


def _json_like(v: Any, lim: Limits, depth: int, budget: list[int]) -> Any:
    """Copy a JSON-like value (str keys, finite numbers, bounded), raising InvalidMessage otherwise."""
    budget[0] -= 1
    if budget[0] < 0:
        raise InvalidMessage("too_large", "density description has too many values")
    if depth > lim.max_density_depth:
        raise InvalidMessage("too_large", "density description nested too deep")
    if v is None or isinstance(v, bool):
        return v
    if isinstance(v, int):
        if not -U63 <= v <= U63:
            raise InvalidMessage("out_of_range", "integer in density description")
        return v
    if isinstance(v, float):
        if not math.isfinite(v):
            raise InvalidMessage("non_finite", "density description")
        return v
    if isinstance(v, str):
        return _str("density string", v, lim.max_string)
    if isinstance(v, list | tuple):
        return [_json_like(x, lim, depth + 1, budget) for x in v]
    if isinstance(v, Mapping):
        out = {}
        for k, x in v.items():
            out[_str("density key", k, 64)] = _json_like(x, lim, depth + 1, budget)
        return out
    raise InvalidMessage("malformed", f"density description holds a {type(v).__name__}")


# ------------------------------------------------------------------------------------ messages
@dataclass(frozen=True)
class CameraSpec:
    """Camera intrinsics as in the scenario's [camera] table (docs/scenario.md)."""

    sensor_length_mm: float  # L_l, along camera y
    sensor_width_mm: float  # L_w, along camera x
    pixels_length: int  # N_l
    pixels_width: int  # N_w

    def __post_init__(self) -> None:
        _rng("sensor_length_mm", self.sensor_length_mm, 1e-3, 1_000.0)
        _rng("sensor_width_mm", self.sensor_width_mm, 1e-3, 1_000.0)
        _int("pixels_length", self.pixels_length, 1, 1_000_000)
        _int("pixels_width", self.pixels_width, 1, 1_000_000)


@dataclass(frozen=True)
class DroneState:
    """A drone's own state, published on ``drone/<id>/state`` (unsigned, ~10 Hz).

    Positions in the swarm ENU frame [m], angles [rad] as in docs/architecture.md ("Frames and units"),
    velocity ENU [m/s],
    ``speed_limit_m_s`` the drone's own horizontal+vertical speed cap (neighbours grow its
    uncertainty with it), ``footprint`` the camera footprint B_i ∩ Q as (x, y) vertices.
    """

    KIND: ClassVar[str] = "state"
    drone_id: int
    boot_id: int
    seq: int
    t: float
    x: float
    y: float
    z: float
    yaw: float
    pan: float
    tilt: float
    focal_mm: float
    vx: float
    vy: float
    vz: float
    speed_limit_m_s: float
    footprint: tuple[tuple[float, float], ...]
    camera: CameraSpec
    limits: Limits = field(default=DEFAULT_LIMITS, repr=False, compare=False)

    def __post_init__(self) -> None:
        lim = self.limits
        _common(self)
        _int("drone_id", self.drone_id, 1, 65535)
        _rng("x", self.x, -lim.max_coord_m, lim.max_coord_m)
        _rng("y", self.y, -lim.max_coord_m, lim.max_coord_m)
        _rng("z", self.z, *lim.z_range_m)
        _rng("yaw", self.yaw, -lim.max_angle_rad, lim.max_angle_rad)
        _rng("pan", self.pan, -math.pi, math.pi)
        _rng("tilt", self.tilt, -math.pi, math.pi)
        _rng("focal_mm", self.focal_mm, *lim.focal_range_mm)
        for n in ("vx", "vy", "vz"):
            _rng(n, getattr(self, n), -lim.max_speed_m_s, lim.max_speed_m_s)
        _rng("speed_limit_m_s", self.speed_limit_m_s, 0.0, lim.max_speed_m_s)
        object.__setattr__(
            self, "footprint", _polygon("footprint", self.footprint, lim, lim.max_footprint_extent_m)
        )
        if not isinstance(self.camera, CameraSpec):
            raise InvalidMessage("malformed", "camera")

    @property
    def position(self) -> tuple[float, float, float]:
        return (self.x, self.y, self.z)

    def to_wire(self) -> dict[str, Any]:
        c = self.camera
        return {
            **_common_wire(self), "id": self.drone_id,
            "pos": [self.x, self.y, self.z], "att": [self.yaw, self.pan, self.tilt], "f": self.focal_mm,
            "vel": [self.vx, self.vy, self.vz], "vmax": self.speed_limit_m_s,
            "fp": [list(p) for p in self.footprint],
            "cam": [c.sensor_length_mm, c.sensor_width_mm, c.pixels_length, c.pixels_width],
        }

    @classmethod
    def from_wire(cls, m: Mapping[str, Any], lim: Limits) -> DroneState:
        pos, att, vel, cam = (_vec(m, k, n) for k, n in (("pos", 3), ("att", 3), ("vel", 3), ("cam", 4)))
        return cls(
            drone_id=m["id"], boot_id=m["boot"], seq=m["seq"], t=m["t"],
            x=pos[0], y=pos[1], z=pos[2], yaw=att[0], pan=att[1], tilt=att[2], focal_mm=m["f"],
            vx=vel[0], vy=vel[1], vz=vel[2], speed_limit_m_s=m["vmax"], footprint=m["fp"],
            camera=CameraSpec(cam[0], cam[1], cam[2], cam[3]), limits=lim,
        )


@dataclass(frozen=True)
class DroneStatus:
    """Diagnostics for the operator on ``drone/<id>/status`` (unsigned, ~1 Hz).

    ``link`` holds small named health figures (e.g. ``{"mavlink_age_s": 0.1, "neighbours": 5}``),
    ``config_version`` the (epoch, counter) of the density configuration the drone runs.
    """

    KIND: ClassVar[str] = "status"
    drone_id: int
    boot_id: int
    seq: int
    t: float
    mode: str
    cost_share: float = 0.0
    gradient_norm: float = 0.0
    link: Mapping[str, float] = field(default_factory=dict)
    config_version: tuple[int, int] | None = None
    drops: int = 0
    limits: Limits = field(default=DEFAULT_LIMITS, repr=False, compare=False)

    def __post_init__(self) -> None:
        _common(self)
        _int("drone_id", self.drone_id, 1, 65535)
        _str("mode", self.mode, 32)
        _rng("cost_share", self.cost_share, -1e30, 1e30)
        _rng("gradient_norm", self.gradient_norm, 0.0, 1e30)
        if not isinstance(self.link, Mapping) or len(self.link) > 16:
            raise InvalidMessage("malformed", "link is not a map of at most 16 entries")
        link = {_str("link key", k, 32): _rng(f"link.{k}", v, -1e30, 1e30) for k, v in self.link.items()}
        object.__setattr__(self, "link", link)
        if self.config_version is not None:
            cv = self.config_version
            if not isinstance(cv, list | tuple) or len(cv) != 2:
                raise InvalidMessage("malformed", "config_version")
            cv = (_int("cv0", cv[0], 0, U64), _int("cv1", cv[1], 0, U63))
            object.__setattr__(self, "config_version", cv)
        _int("drops", self.drops, 0, U63)

    def to_wire(self) -> dict[str, Any]:
        return {
            **_common_wire(self), "id": self.drone_id, "mode": self.mode, "cost": self.cost_share,
            "grad": self.gradient_norm, "link": dict(self.link),
            "cv": list(self.config_version) if self.config_version else None, "drops": self.drops,
        }

    @classmethod
    def from_wire(cls, m: Mapping[str, Any], lim: Limits) -> DroneStatus:
        return cls(
            drone_id=m["id"], boot_id=m["boot"], seq=m["seq"], t=m["t"], mode=m["mode"],
            cost_share=m["cost"], gradient_norm=m["grad"], link=m["link"], config_version=m["cv"],
            drops=m["drops"], limits=lim,
        )


@dataclass(frozen=True)
class Ack:
    """A drone's answer to a Command, on ``drone/<id>/ack``."""

    KIND: ClassVar[str] = "ack"
    drone_id: int
    boot_id: int
    seq: int
    t: float
    command_id: int
    accepted: bool
    detail: str = ""
    limits: Limits = field(default=DEFAULT_LIMITS, repr=False, compare=False)

    def __post_init__(self) -> None:
        _common(self)
        _int("drone_id", self.drone_id, 1, 65535)
        _int("command_id", self.command_id, 0, U63)
        if not isinstance(self.accepted, bool):
            raise InvalidMessage("malformed", "accepted")
        _str("detail", self.detail, self.limits.max_string)

    def to_wire(self) -> dict[str, Any]:
        return {**_common_wire(self), "id": self.drone_id, "cid": self.command_id, "ok": self.accepted,
                "why": self.detail}

    @classmethod
    def from_wire(cls, m: Mapping[str, Any], lim: Limits) -> Ack:
        return cls(drone_id=m["id"], boot_id=m["boot"], seq=m["seq"], t=m["t"], command_id=m["cid"],
                   accepted=m["ok"], detail=m["why"], limits=lim)


@dataclass(frozen=True)
class DensityConfig:
    """The operator's "where to look" (docs/scenario.md, "Who holds what"), on ``config/density`` — signed.

    ``boot_id``/``seq`` are the operator (epoch, counter): ``version``. ``density`` is an opaque,
    size-capped JSON-like description the coverage engine parses, e.g.
    ``{"gaussian": [{"weight": 1.0, "center": [0, 20], "scale": [20, 40]}]}``. Exactly one of
    ``baseline`` (Y, m²/pixel) and ``gsd_cm``. ``origin`` = (lat_deg, lon_deg, alt_m) of the swarm
    frame: a drone refuses a configuration whose origin differs from its own.
    """

    KIND: ClassVar[str] = "density"
    boot_id: int
    seq: int
    t: float
    region: tuple[tuple[float, float], ...]
    density: Mapping[str, Any]
    origin: tuple[float, float, float]
    baseline: float | None = None
    gsd_cm: float | None = None
    aoi_threshold: float = 0.0
    target_coverage: float | None = None
    limits: Limits = field(default=DEFAULT_LIMITS, repr=False, compare=False)

    def __post_init__(self) -> None:
        lim = self.limits
        _common(self)
        object.__setattr__(self, "region", _polygon("region", self.region, lim, lim.max_region_extent_m))
        if not isinstance(self.density, Mapping):
            raise InvalidMessage("malformed", "density is not a map")
        object.__setattr__(self, "density", _json_like(self.density, lim, 0, [lim.max_density_nodes]))
        if (self.baseline is None) == (self.gsd_cm is None):
            raise InvalidMessage("malformed", "exactly one of baseline and gsd_cm")
        _opt("baseline", self.baseline, 1e-12, 1e12)
        _opt("gsd_cm", self.gsd_cm, 1e-6, 1e6)
        _rng("aoi_threshold", self.aoi_threshold, 0.0, 1e12)
        _opt("target_coverage", self.target_coverage, 0.0, 1.0)
        o = self.origin
        if not isinstance(o, list | tuple) or len(o) != 3:
            raise InvalidMessage("malformed", "origin is not [lat, lon, alt]")
        object.__setattr__(self, "origin", (_rng("lat", o[0], -90, 90), _rng("lon", o[1], -180, 180),
                                            _rng("alt", o[2], -1_000, 10_000)))

    @property
    def version(self) -> tuple[int, int]:
        return (self.boot_id, self.seq)

    def to_wire(self) -> dict[str, Any]:
        obj = {"baseline": self.baseline} if self.baseline is not None else {"gsd_cm": self.gsd_cm}
        return {**_common_wire(self), "region": [list(p) for p in self.region], "density": self.density,
                "obj": obj, "aoi": self.aoi_threshold, "target": self.target_coverage,
                "origin": list(self.origin)}

    @classmethod
    def from_wire(cls, m: Mapping[str, Any], lim: Limits) -> DensityConfig:
        obj = m["obj"]
        if not isinstance(obj, Mapping) or len(obj) != 1 or not set(obj) <= {"baseline", "gsd_cm"}:
            raise InvalidMessage("malformed", "obj must be {baseline: Y} or {gsd_cm: g}")
        return cls(boot_id=m["boot"], seq=m["seq"], t=m["t"], region=m["region"], density=m["density"],
                   origin=m["origin"], baseline=obj.get("baseline"), gsd_cm=obj.get("gsd_cm"),
                   aoi_threshold=m["aoi"], target_coverage=m["target"], limits=lim)


@dataclass(frozen=True)
class ViewAngleConfig:
    """Desired view angles for one drone (eq. 27), on ``config/view_angle/<id>`` — signed.

    An angle left None is not driven by eq. 27 (the gradient may drive it). All three None means
    cleared. ``rate_rad_s`` caps the tracking rate, ``gain`` is eq. 27's k (None: the drone's own).
    """

    KIND: ClassVar[str] = "view_angle"
    boot_id: int
    seq: int
    t: float
    drone_id: int
    yaw: float | None = None
    pan: float | None = None
    tilt: float | None = None
    rate_rad_s: float | None = None
    gain: float | None = None
    limits: Limits = field(default=DEFAULT_LIMITS, repr=False, compare=False)

    def __post_init__(self) -> None:
        _common(self)
        _int("drone_id", self.drone_id, 1, 65535)
        _opt("yaw", self.yaw, -self.limits.max_angle_rad, self.limits.max_angle_rad)
        _opt("pan", self.pan, -math.pi, math.pi)
        _opt("tilt", self.tilt, -math.pi, math.pi)
        _opt("rate_rad_s", self.rate_rad_s, 0.0, 100.0)
        _opt("gain", self.gain, 0.0, 1e6)

    @property
    def version(self) -> tuple[int, int]:
        return (self.boot_id, self.seq)

    @property
    def cleared(self) -> bool:
        return self.yaw is None and self.pan is None and self.tilt is None

    def to_wire(self) -> dict[str, Any]:
        return {**_common_wire(self), "id": self.drone_id, "yaw": self.yaw, "pan": self.pan,
                "tilt": self.tilt, "rate": self.rate_rad_s, "gain": self.gain}

    @classmethod
    def from_wire(cls, m: Mapping[str, Any], lim: Limits) -> ViewAngleConfig:
        return cls(boot_id=m["boot"], seq=m["seq"], t=m["t"], drone_id=m["id"], yaw=m["yaw"], pan=m["pan"],
                   tilt=m["tilt"], rate_rad_s=m["rate"], gain=m["gain"], limits=lim)


ACTIONS = ("start", "hold", "land", "rtl")


@dataclass(frozen=True)
class Command:
    """An operator command on ``cmd/<id>`` or ``cmd/all`` — signed; each drone answers an Ack."""

    KIND: ClassVar[str] = "cmd"
    boot_id: int
    seq: int
    t: float
    command_id: int
    action: str
    target: int | str  # a drone id or "all"
    limits: Limits = field(default=DEFAULT_LIMITS, repr=False, compare=False)

    def __post_init__(self) -> None:
        _common(self)
        _int("command_id", self.command_id, 0, U63)
        if self.action not in ACTIONS:
            raise InvalidMessage("out_of_range", f"action {self.action!r} not in {ACTIONS}")
        if self.target != "all":
            _int("target", self.target, 1, 65535)

    @property
    def version(self) -> tuple[int, int]:
        return (self.boot_id, self.seq)

    def to_wire(self) -> dict[str, Any]:
        return {**_common_wire(self), "cid": self.command_id, "act": self.action, "tgt": self.target}

    @classmethod
    def from_wire(cls, m: Mapping[str, Any], lim: Limits) -> Command:
        return cls(boot_id=m["boot"], seq=m["seq"], t=m["t"], command_id=m["cid"], action=m["act"],
                   target=m["tgt"], limits=lim)


Message = DroneState | DroneStatus | Ack | DensityConfig | ViewAngleConfig | Command
OperatorMessage = DensityConfig | ViewAngleConfig | Command
KINDS: dict[str, type[Any]] = {
    c.KIND: c for c in (DroneState, DroneStatus, Ack, DensityConfig, ViewAngleConfig, Command)
}


def _common(m: Any) -> None:
    _int("boot_id", m.boot_id, 0, U64)
    _int("seq", m.seq, 0, U63)
    _rng("t", m.t, 0.0, 1e11)


def _common_wire(m: Any) -> dict[str, Any]:
    return {"v": SCHEMA_VERSION, "k": m.KIND, "boot": m.boot_id, "seq": m.seq, "t": m.t}


def _vec(m: Mapping[str, Any], key: str, n: int) -> Sequence[Any]:
    v = m[key]
    if not isinstance(v, list) or len(v) != n:
        raise InvalidMessage("malformed", f"{key} is not a list of {n}")
    return v


# ------------------------------------------------------------------------------------ codec
def size_cap(kind: str, lim: Limits = DEFAULT_LIMITS) -> int:
    """The encoded-size cap of a message kind in bytes."""
    return {
        "state": lim.max_state_bytes, "status": lim.max_status_bytes, "ack": lim.max_status_bytes,
        "density": lim.max_config_bytes, "view_angle": lim.max_command_bytes, "cmd": lim.max_command_bytes,
    }[kind]


def encode(msg: Message) -> bytes:
    """msgpack bytes of a message; raises InvalidMessage('too_large') over its size cap."""
    data: bytes = msgpack.packb(msg.to_wire(), use_bin_type=True)
    if len(data) > size_cap(msg.KIND, msg.limits):
        raise InvalidMessage("too_large", f"{msg.KIND} is {len(data)} bytes")
    return data


def unpack_map(data: bytes, max_bytes: int) -> dict[str, Any]:
    """Bounded msgpack decode of one map; InvalidMessage on anything else."""
    if not isinstance(data, bytes | bytearray | memoryview):
        raise InvalidMessage("malformed", "payload is not bytes")
    if len(data) > max_bytes:
        raise InvalidMessage("too_large", f"{len(data)} bytes > {max_bytes}")
    try:
        m = msgpack.unpackb(
            bytes(data), raw=False, strict_map_key=True, use_list=True,
            max_str_len=max_bytes, max_bin_len=max_bytes,
            max_array_len=max_bytes, max_map_len=max_bytes,
        )
    except Exception as e:  # msgpack raises many types on hostile input
        raise InvalidMessage("malformed", f"not msgpack: {type(e).__name__}") from None
    if not isinstance(m, dict):
        raise InvalidMessage("malformed", "not a map")
    return m


def from_map(m: Mapping[str, Any], lim: Limits = DEFAULT_LIMITS, expect_kind: str | None = None) -> Message:
    """Build and validate a message from its decoded wire map."""
    if m.get("v") != SCHEMA_VERSION:
        raise InvalidMessage("schema_version", repr(m.get("v"))[:32])
    kind = m.get("k")
    cls = KINDS.get(kind) if isinstance(kind, str) else None
    if cls is None or (expect_kind is not None and kind != expect_kind):
        raise InvalidMessage("unknown_kind", repr(kind)[:32])
    try:
        msg: Message = cls.from_wire(m, lim)
    except KeyError as e:
        raise InvalidMessage("malformed", f"missing field {e}") from None
    except InvalidMessage:
        raise
    except (TypeError, ValueError, AttributeError) as e:
        raise InvalidMessage("malformed", str(e)[:80]) from None
    return msg


def decode(data: bytes, lim: Limits = DEFAULT_LIMITS, expect_kind: str | None = None) -> Message:
    """Decode and validate an unsigned message (state, status, ack). Raises InvalidMessage."""
    cap = size_cap(expect_kind, lim) if expect_kind in ("state", "status", "ack") else lim.max_state_bytes
    return from_map(unpack_map(data, cap), lim, expect_kind)
