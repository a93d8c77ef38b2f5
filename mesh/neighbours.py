"""The neighbour table: latest state and footprint of each neighbour, its age, liveliness, relevance.

Two views, both from the same entries:

* **coverage** — neighbours that are *live* (liveliness token present) and *fresh* (last state no
  older than ``quiet_after_s``) and whose footprint can overlap ours (distance between footprints not
  more than what the neighbour could have moved since: ``speed_limit × age``, plus a margin). A lost
  token or a quiet neighbour leaves this set at once.
* **avoidance** — every neighbour heard within ``forget_after_s``, live or not, with its last
  position and an uncertainty radius ``speed_limit × age`` that keeps growing while it is silent;
  returned when that disc comes within the detection radius. On a lossy radio a lost token does not
  mean the drone has landed, so it stays here until heard again or forgotten.

Ages come from the messages' HLC timestamps (``t``) against the caller's ``now`` from the same
time base (``mesh.timebase``), scaled by ``time_scale`` for a faster-than-real-time simulation.
The table is thread-safe and bounded (``max_entries``); all methods are cheap and never block.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Sequence
from dataclasses import dataclass

from shapely.geometry import Polygon

from mesh.messages import DroneState, strictly_convex


@dataclass(frozen=True)
class Neighbour:
    """One neighbour as seen at time ``now``."""

    state: DroneState
    age_s: float  # since its last state, in (scaled) seconds
    alive: bool  # liveliness token present
    fresh: bool  # age_s <= quiet_after_s
    uncertainty_m: float  # radius it may have moved since: speed_limit_m_s × age_s

    @property
    def drone_id(self) -> int:
        return self.state.drone_id


@dataclass
class _Entry:
    state: DroneState
    box: tuple[float, float, float, float] | None = None  # footprint bounds (x0, y0, x1, y1)
    convex: bool | None = None  # footprint strictly convex (the usual case): no shapely polygon needed
    poly: Polygon | None = None  # only for a footprint that is not convex, built when first needed

    def bounds(self) -> tuple[float, float, float, float]:
        if self.box is None:
            self.box = _bounds(self.state.footprint)
        return self.box

    def is_convex(self) -> bool:
        if self.convex is None:
            self.convex = strictly_convex(self.state.footprint)
        return self.convex

    def polygon(self) -> Polygon:
        if self.poly is None:
            self.poly = Polygon(self.state.footprint)
        return self.poly


def _bounds(pts: Sequence[tuple[float, float]]) -> tuple[float, float, float, float]:
    xs, ys = [p[0] for p in pts], [p[1] for p in pts]
    return min(xs), min(ys), max(xs), max(ys)


def convex_within(a: Sequence[tuple[float, float]], b: Sequence[tuple[float, float]], reach_m: float) -> bool:
    """Whether two strictly convex rings (not closed, either orientation) are at most ``reach_m`` apart,
    in plain floats: shapely needs ≈ 9 µs to build each polygon, this ≈ 3–7 µs for two quadrilaterals.

    Separating axes: the distance is at least the gap between the projections on any unit outward edge
    normal, and two convex polygons with no gap on any edge normal meet. Disjoint, they are nearest at a
    vertex of one and an edge of the other."""
    worst = -math.inf
    for ring, other in ((a, b), (b, a)):
        # outward normal of the edge p -> q: (qy − py, px − qx) counter-clockwise, the opposite clockwise
        sign = 1.0 if _twice_signed_area(ring) > 0.0 else -1.0
        px, py = ring[-1]
        for qx, qy in ring:
            nx, ny = sign * (qy - py), sign * (px - qx)
            offset = nx * qx + ny * qy  # the ring lies on the inner side: its projection is at most this
            nearest = min([nx * x + ny * y for x, y in other])
            gap = (nearest - offset) / math.hypot(nx, ny)
            if gap > reach_m:
                return False
            worst = max(worst, gap)
            px, py = qx, qy
    if worst <= 0.0:
        return True
    return min(_ring_vertex_gap(a, b), _ring_vertex_gap(b, a)) <= reach_m


def _twice_signed_area(ring: Sequence[tuple[float, float]]) -> float:
    px, py = ring[-1]
    total = 0.0
    for qx, qy in ring:
        total += px * qy - qx * py
        px, py = qx, qy
    return total


def _ring_vertex_gap(ring: Sequence[tuple[float, float]], points: Sequence[tuple[float, float]]) -> float:
    """The least distance from any of ``points`` to an edge of ``ring``."""
    best = math.inf
    px, py = ring[-1]
    for qx, qy in ring:
        ex, ey = qx - px, qy - py
        length_sq = ex * ex + ey * ey
        for x, y in points:
            t = 0.0 if length_sq == 0.0 else min(1.0, max(0.0, ((x - px) * ex + (y - py) * ey) / length_sq))
            best = min(best, math.hypot(x - px - t * ex, y - py - t * ey))
        px, py = qx, qy
    return best


def _box_gap(a: tuple[float, float, float, float], b: tuple[float, float, float, float]) -> float:
    """Distance between two axis-aligned boxes: never more than between the shapes inside them."""
    dx = max(a[0] - b[2], b[0] - a[2], 0.0)
    dy = max(a[1] - b[3], b[1] - a[3], 0.0)
    return math.hypot(dx, dy)


class NeighbourTable:
    """Latest state per neighbour (never our own id), bounded, thread-safe."""

    def __init__(
        self, own_id: int, *, quiet_after_s: float = 1.0, forget_after_s: float = 60.0,
        max_entries: int = 64, require_liveliness: bool = True, time_scale: float = 1.0,
    ) -> None:
        self.own_id = own_id
        self.quiet_after_s = quiet_after_s
        self.forget_after_s = forget_after_s
        self.max_entries = max_entries
        self.require_liveliness = require_liveliness
        self.time_scale = time_scale
        self._lock = threading.Lock()
        self._entries: dict[int, _Entry] = {}
        self._alive: set[int] = set()

    # ------------------------------------------------------------------ updates (from callbacks)
    def update(self, state: DroneState, now: float) -> bool:
        """Record a validated state. False if the table is full of live neighbours (not recorded)."""
        did = state.drone_id
        if did == self.own_id:
            return True
        with self._lock:
            old = self._entries.get(did)
            if old is not None and old.state.boot_id == state.boot_id and old.state.seq >= state.seq:
                return True  # reordered duplicate: keep the newer one
            if old is None and len(self._entries) >= self.max_entries and not self._evict_one(now):
                return False
            self._entries[did] = _Entry(state)
            return True

    def set_alive(self, drone_id: int, alive: bool) -> None:
        """Liveliness token of `drone_id` appeared (True) or disappeared (False)."""
        with self._lock:
            if alive:
                if len(self._alive) < 4 * self.max_entries:
                    self._alive.add(drone_id)
            else:
                self._alive.discard(drone_id)

    def prune(self, now: float) -> list[int]:
        """Forget neighbours silent for longer than ``forget_after_s``; returns their ids."""
        with self._lock:
            gone = [d for d, e in self._entries.items() if self._age(e, now) > self.forget_after_s]
            for d in gone:
                del self._entries[d]
            return gone

    def _evict_one(self, now: float) -> bool:
        candidates = [(self._age(e, now), d) for d, e in self._entries.items()
                      if d not in self._alive or self._age(e, now) > self.quiet_after_s]
        if not candidates:
            return False
        del self._entries[max(candidates)[1]]
        return True

    # ------------------------------------------------------------------ queries (from the app)
    def _age(self, e: _Entry, now: float) -> float:
        return max(0.0, now - e.state.t) * self.time_scale

    def _is_alive(self, drone_id: int) -> bool:
        return drone_id in self._alive or not self.require_liveliness

    @staticmethod
    def _uncertainty_m(e: _Entry, age_s: float) -> float:
        """How far the neighbour may have moved since its held state: speed limit × age."""
        return e.state.speed_limit_m_s * age_s

    def _view(self, e: _Entry, now: float) -> Neighbour:
        age = self._age(e, now)
        return Neighbour(
            state=e.state, age_s=age, alive=self._is_alive(e.state.drone_id),
            fresh=age <= self.quiet_after_s, uncertainty_m=self._uncertainty_m(e, age),
        )

    def get(self, drone_id: int, now: float) -> Neighbour | None:
        with self._lock:
            e = self._entries.get(drone_id)
            return None if e is None else self._view(e, now)

    def all(self, now: float) -> list[Neighbour]:
        """Every entry still held, sorted by drone id."""
        with self._lock:
            return [self._view(e, now) for _, e in sorted(self._entries.items())]

    def far_ids(self, own: DroneState, now: float, clearance_m: float, footprint_margin_m: float,
                younger_than_s: float, travel_s: float) -> set[int]:
        """Neighbours that cannot matter for a while on what is held: a state younger than
        ``younger_than_s``, whose position stays more than ``clearance_m`` (horizontal) and whose
        footprint's box more than ``footprint_margin_m`` from ours even after both drones fly towards each
        other at their speed limits for ``travel_s``. A drain need not open their newer states yet: the
        queries still grow a held state's uncertainty with its age, so nothing is assumed."""
        own_box = _bounds(own.footprint)
        out = set()
        with self._lock:
            for d, e in self._entries.items():
                s = e.state
                age = (now - s.t) * self.time_scale
                if not 0.0 <= age < younger_than_s:
                    continue
                travel = travel_s * (s.speed_limit_m_s + own.speed_limit_m_s)
                if (math.hypot(s.x - own.x, s.y - own.y) - travel > clearance_m
                        and _box_gap(own_box, e.bounds()) - travel > footprint_margin_m):
                    out.add(d)
        return out

    def alive_ids(self) -> set[int]:
        with self._lock:
            return set(self._alive)

    def coverage_neighbours(
        self, own_footprint: Sequence[tuple[float, float]], now: float, margin_m: float = 0.0,
    ) -> list[Neighbour]:
        """Live, fresh neighbours whose footprints can overlap `own_footprint`."""
        own_box = _bounds(own_footprint)
        own_convex: bool | None = None  # decided only if some neighbour passes the bounding-box test
        own: Polygon | None = None  # only for a footprint that is not convex
        with self._lock:
            out = []
            for d, e in sorted(self._entries.items()):
                if not self._is_alive(d):
                    continue
                age = self._age(e, now)
                if age > self.quiet_after_s:
                    continue
                reach = margin_m + self._uncertainty_m(e, age)
                if _box_gap(own_box, e.bounds()) > reach:
                    continue  # the boxes are already too far apart: so are the footprints
                if own_convex is None:
                    own_convex = strictly_convex(own_footprint)
                if own_convex and e.is_convex():
                    near = convex_within(own_footprint, e.state.footprint, reach)
                else:
                    own = own if own is not None else Polygon(own_footprint)
                    near = own.distance(e.polygon()) <= reach
                if near:
                    out.append(self._view(e, now))
            return out

    def avoidance_neighbours(
        self, own_position: Sequence[float], detection_radius_m: float, now: float,
        distance: str = "horizontal",
    ) -> list[Neighbour]:
        """Every held neighbour whose uncertainty disc (last position, speed_limit × age) comes
        within `detection_radius_m` of `own_position` (x, y, z); ``distance`` "horizontal" or "3d"."""
        px, py, pz = own_position[0], own_position[1], own_position[2]
        with self._lock:
            out = []
            for _, e in sorted(self._entries.items()):
                age = self._age(e, now)
                if age > self.forget_after_s:
                    continue
                s = e.state
                d = (math.hypot(s.x - px, s.y - py) if distance == "horizontal"
                     else math.sqrt((s.x - px) ** 2 + (s.y - py) ** 2 + (s.z - pz) ** 2))
                if d - self._uncertainty_m(e, age) <= detection_radius_m:
                    out.append(self._view(e, now))
            return out
