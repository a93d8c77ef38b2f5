"""The coverage cost J (eq. 13) and its analytic gradient (Theorem 1, corrected per docs/errata.md E1–E6).

Method. Footprints B_i are convex (four half-planes, eq. 19), so the region each drone sees splits into
convex *cells* seen by one fixed camera set S. On a cell the integrand is smooth, and it is integrated
with Gauss rules on the cell's fan triangles (``quadrature``), split finer where the density or the
distance-squared term varies on a shorter length. The cost is

    J = Y ∫_Q φ − Σ_cells ∫_cell (Y − J_S) φ,     J_S(q) = 1 / (1/Y + Σ_{j∈S} K_j / ‖q − p_j‖²),

the first term a constant of the region and map (computed once), the second a sum over covered cells
only. Each drone builds the cells of its own footprint from its own camera and the cameras whose
footprints overlap it (what it learns from its neighbours); a global cell seen by |S| cameras is in |S|
drones' lists and is weighted 1/|S|. The gradient of drone i has an interior term (position and focal
length, through K_i/‖q − p_i‖²) and a boundary term on every cell edge that lies on one of camera i's
four face lines (docs/errata.md E6: only those segments, split where other cameras' edges cross, jump
J_S − J_{S∖i}); edges on ∂Q or on density-piece edges do not move and contribute nothing.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import shapely
from numpy.typing import NDArray
from shapely.geometry import Polygon, box
from shapely.strtree import STRtree

from companion.coverage.camera import CameraSpec, CameraState
from companion.coverage.density import DensityMap
from companion.coverage.geometry import (
    ConvexCell,
    HalfPlane,
    RawCell,
    cell_from_polygon,
    clip_convex_raw,
    fan_triangles,
    is_convex,
    split_cells,
)
from companion.coverage.quadrature import segments_points_xy, triangles_points, triangles_points_xy

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Camera:
    """One drone's camera: its sensor and its state χ."""

    spec: CameraSpec
    state: CameraState


@dataclass(frozen=True)
class QuadratureSettings:
    """Gauss orders and how finely cells are split.

    A piece is at most ``density_fraction`` × the density's length scale and ``height_fraction`` × the
    camera height long. The defaults give J to about 1e-10 relative on the paper's cases.
    """

    triangle_order: int = 6
    segment_order: int = 8
    density_fraction: float = 0.5
    height_fraction: float = 0.5


@dataclass(frozen=True)
class DroneTerms:
    """What one drone computes from its own camera and its overlapping neighbours.

    ``gradient``: ∂J/∂[x, y, z, yaw, pan, tilt, f], per m, rad and mm. ``covered_value``: this drone's
    1/|S|-weighted share of ∫_{∪B}(Y − J_S)φ (so Σ_i covered_value = Y∫_Qφ − J). ``marginal_value``:
    ∫_{B_i}(J_{S∖i} − J_S)φ, how much J would rise without this camera (its "cost share").
    ``covered_mass``: its 1/|S|-weighted share of ∫_{∪B} φ. ``neighbours_used``: the indices, in the
    list given to ``drone_terms``, of the neighbours whose footprints meet the own one (the others were
    skipped).
    """

    gradient: FloatArray
    covered_value: float
    marginal_value: float
    covered_mass: float
    cell_count: int
    neighbours_used: tuple[int, ...] = ()


class _Prepared:
    """Per-camera geometry reused by every integral: position, gain K, the face normals n_k = Rᵀ e_k and
    the ground half-planes, in plain floats (on 3-vectors and 3 × 3 matrices numpy's per-call cost is far
    above the arithmetic; the boundary term's derivatives are in ``_boundary_gradient``).

    The footprint (clipped to ``clip_box``) and its bounding box are computed only with ``with_footprint``
    (the own camera): a neighbour is tested against the own footprint directly (``overlaps``).
    """

    def __init__(self, camera: Camera, local_index: int, clip_box: ConvexCell, with_footprint: bool = True) -> None:
        st, spec = camera.state, camera.spec
        self.position = (st.x, st.y, st.z)
        self.focal_mm = st.focal_mm
        self.gain = spec.information_gain(st.focal_mm)  # K
        normals = _world_normals(spec, st)
        base = 4 * local_index
        self.halfplanes = [((nx, ny), nx * st.x + ny * st.y + nz * st.z, base + k)
                           for k, (nx, ny, nz) in enumerate(normals)]
        self.normals = normals
        self.spec, self.state = spec, st
        self.footprint: tuple[list[tuple[float, float]], list[int]] | None = None
        self.bbox: tuple[float, float, float, float] | None = None
        if with_footprint and st.z > 0:
            self.footprint = clip_convex_raw(list(clip_box.vertices), list(clip_box.labels), self.halfplanes)
            if self.footprint is not None:
                xs = [v[0] for v in self.footprint[0]]
                ys = [v[1] for v in self.footprint[0]]
                self.bbox = (min(xs), min(ys), max(xs), max(ys))

    def overlaps(self, other: _Prepared) -> bool:
        """Whether other's footprint meets this one's (which must have been computed)."""
        if self.footprint is None or other.position[2] <= 0.0:
            return False
        return clip_convex_raw(self.footprint[0], self.footprint[1], other.halfplanes) is not None

    def planes_that_may_cut(self, other: _Prepared) -> list[HalfPlane]:
        """other's half-planes except those containing this footprint with a margin: every cell lies in
        the footprint (up to rounding, far below the margin), so such a half-plane has every cell vertex
        strictly inside, never cuts and never excludes a cell; ``split_cells`` gives the same cells without
        evaluating it."""
        assert self.footprint is not None
        verts = self.footprint[0]
        extent = max(max(abs(x), abs(y)) for x, y in verts)
        kept = []
        for plane in other.halfplanes:
            (ax, ay), b, _ = plane
            margin = 1e-9 * (1.0 + abs(b) + (abs(ax) + abs(ay)) * extent)
            if max(ax * x + ay * y - b for x, y in verts) >= -margin:
                kept.append(plane)
        return kept


class CoverageProblem:
    """A region Q, a density φ and a baseline Y: everything J depends on besides the cameras."""

    def __init__(
        self,
        region: Polygon,
        density: DensityMap,
        baseline_m2_per_px: float,
        quadrature: QuadratureSettings | None = None,
    ) -> None:
        if not (np.isfinite(baseline_m2_per_px) and baseline_m2_per_px > 0):
            raise ValueError(f"the baseline Y must be positive and finite, got {baseline_m2_per_px!r}")
        self.region = region
        self.density = density
        self.baseline = float(baseline_m2_per_px)
        self.quadrature = quadrature or QuadratureSettings()
        self._pieces = density.pieces(region)
        self._piece_cells = [cell_from_polygon(p.polygon) for p in self._pieces]
        self._tree = STRtree([p.polygon for p in self._pieces]) if self._pieces else None
        self._piece_bounds = [p.polygon.bounds for p in self._pieces]
        evaluators = {id(p.evaluate) for p in self._pieces}
        self._shared_evaluator = self._pieces[0].evaluate if len(evaluators) == 1 else None
        x0, y0, x1, y1 = region.bounds
        span = max(x1 - x0, y1 - y0, 1.0)
        self._clip_box = cell_from_polygon(box(x0 - span, y0 - span, x1 + span, y1 + span))
        self.density_mass = self._mass_of_region()
        self._last_footprint: tuple[Camera, list[tuple[float, float]], Polygon | None] | None = None
        # a convex Q as half-planes a·q <= b: a footprint with every corner inside needs no overlay
        self._region_halfplanes: list[tuple[float, float, float]] | None = None
        if is_convex(region):
            ring = cell_from_polygon(region).vertices  # counter-clockwise
            self._region_halfplanes = [
                (qy - py, px - qx, (qy - py) * px + (px - qx) * py)
                for (px, py), (qx, qy) in zip(ring, ring[1:] + ring[:1], strict=True)
            ]

    # -- public ------------------------------------------------------------------------------------
    def footprint(self, camera: Camera) -> Polygon:
        """B_i ∩ Q as a shapely polygon (empty if the camera sees none of Q)."""
        vertices = self.footprint_vertices(camera)  # remembers this camera's footprint
        assert self._last_footprint is not None
        cam, ring, poly = self._last_footprint
        if poly is None:  # B_i ⊂ Q: its polygon is built only now that one is asked for
            poly = Polygon(vertices) if vertices else Polygon()
            self._last_footprint = (cam, ring, poly)
        return poly

    def footprint_vertices(self, camera: Camera) -> list[tuple[float, float]]:
        """The vertices of B_i ∩ Q (the ring, not closed; [] if the camera sees none of Q). When B_i lies
        inside a convex Q, no shapely polygon is built: the control tick publishes these vertices and
        finds its neighbours with them, and a polygon would cost more than both."""
        last = self._last_footprint
        if last is not None and last[0] == camera:  # the same camera again (``footprint``, the monitor)
            return list(last[1])
        vertices = self._footprint_unclipped(camera)
        poly: Polygon | None = None
        if vertices is None:
            vertices, poly = [], Polygon()
        elif not self._inside_region(vertices):
            inter = Polygon(vertices).intersection(self.region)
            poly = inter if isinstance(inter, Polygon) else _largest_polygon(inter)
            vertices = [] if poly.is_empty else [(float(x), float(y)) for x, y in poly.exterior.coords[:-1]]
        self._last_footprint = (camera, vertices, poly)
        return list(vertices)

    def _footprint_unclipped(self, camera: Camera) -> list[tuple[float, float]] | None:
        """B_i's vertices before clipping to Q (clipped to the large working box only), or None."""
        prep = _Prepared(camera, 0, self._clip_box)
        return None if prep.footprint is None else prep.footprint[0]

    def _inside_region(self, vertices: Sequence[tuple[float, float]]) -> bool:
        """Every vertex in the convex Q (False when Q is not convex: the caller then clips)."""
        hp = self._region_halfplanes
        return hp is not None and all(ax * x + ay * y <= b for ax, ay, b in hp for x, y in vertices)

    def drone_terms(self, own: Camera, neighbours: Sequence[Camera] = ()) -> DroneTerms:
        """Gradient and shares of one drone from its camera and its neighbours' (any; those whose
        footprints cannot overlap are skipped)."""
        own_prep = _Prepared(own, 0, self._clip_box)
        others: list[_Prepared] = []
        used: list[int] = []
        for k, n in enumerate(neighbours):
            candidate = _Prepared(n, len(others) + 1, self._clip_box, with_footprint=False)
            if own_prep.overlaps(candidate):
                others.append(candidate)
                used.append(k)
        cams = [own_prep, *others]
        cells = self._cells(own_prep, [own_prep.planes_that_may_cut(o) for o in others])
        return self._integrate(cams, cells, tuple(used))

    def cost_and_gradients(self, cameras: Mapping[int, Camera]) -> tuple[float, dict[int, DroneTerms]]:
        """J (eq. 13) and each drone's terms, every drone using all the others as neighbours."""
        terms: dict[int, DroneTerms] = {}
        for drone_id, cam in cameras.items():
            others = [c for k, c in cameras.items() if k != drone_id]
            terms[drone_id] = self.drone_terms(cam, others)
        cost = self.baseline * self.density_mass - sum(t.covered_value for t in terms.values())
        return cost, terms

    def cost(self, cameras: Mapping[int, Camera]) -> float:
        """J alone."""
        return self.cost_and_gradients(cameras)[0]

    # -- cells ---------------------------------------------------------------------------------------
    def _pieces_near(self, bbox: tuple[float, float, float, float]) -> list[int]:
        """Indices (ascending) of the density pieces whose bounding box meets ``bbox``: what
        ``STRtree.query(box(*bbox))`` returns, without building a shapely box per call for few pieces."""
        x0, y0, x1, y1 = bbox
        if len(self._piece_bounds) <= 64:  # a Python scan is cheaper than the shapely box + query up to ~100
            return [k for k, (a, b, c, d) in enumerate(self._piece_bounds) if a <= x1 and c >= x0 and b <= y1
                    and d >= y0]
        assert self._tree is not None
        return sorted(int(k) for k in self._tree.query(box(*bbox)))

    def _cells(self, own: _Prepared, others: list[list[HalfPlane]]) -> list[RawCell]:
        """Cells of own's footprint: (vertices, labels, density piece index, bit mask of local cameras
        seeing it); ``others``: the overlapping neighbours' half-planes (those that may cut), in local order."""
        if own.bbox is None or self._tree is None:
            return []
        cells: list[RawCell] = []
        for piece_index in self._pieces_near(own.bbox):
            piece = self._piece_cells[piece_index]
            inside = clip_convex_raw(list(piece.vertices), list(piece.labels), own.halfplanes)
            if inside is not None:
                cells.append((inside[0], inside[1], piece_index, 1))
        for local, planes in enumerate(others, start=1):
            cells = split_cells(cells, planes, 1 << local)
        return cells

    # -- integrals -----------------------------------------------------------------------------------
    def _max_piece(self, cams: list[_Prepared]) -> float:
        q = self.quadrature
        return min(
            q.density_fraction * self.density.length_scale_m,
            q.height_fraction * min(float(c.position[2]) for c in cams),
        )

    def _phi(self, points: FloatArray, piece_of_point: NDArray[np.intp] | None) -> FloatArray:
        """φ at points (P, 2); ``piece_of_point`` is needed only when the pieces have different evaluators."""
        if self._shared_evaluator is not None:
            return self._shared_evaluator(points)
        assert piece_of_point is not None
        phi = np.empty(len(points))
        evaluators: dict[int, list[int]] = {}
        for piece in np.unique(piece_of_point):
            evaluators.setdefault(id(self._pieces[piece].evaluate), []).append(int(piece))
        for pieces in evaluators.values():
            sel = np.isin(piece_of_point, pieces)
            phi[sel] = self._pieces[pieces[0]].evaluate(points[sel])
        return phi

    def _integrate(self, cams: list[_Prepared], cells: list[RawCell], used: tuple[int, ...] = ()) -> DroneTerms:
        """One pass over all cells: every quadrature point of every cell (interior, then the edges on own's
        face lines) is generated, evaluated and reduced with a fixed number of numpy calls, so the cost
        per tick is a few dozen calls plus one Python loop over the cells."""
        if not cells:
            return DroneTerms(np.zeros(7), 0.0, 0.0, 0.0, 0)  # B_i sees none of Q: nobody shares anything
        q = self.quadrature
        max_piece = self._max_piece(cams)
        y_inv = 1.0 / self.baseline
        n = len(cams)
        own = cams[0]
        shared_phi = self._shared_evaluator is not None
        planar_inv = [1.0 / math.hypot(nx, ny) for nx, ny, _ in own.normals]  # 1/‖n_k,xy‖

        # per cell, in plain lists: fan triangles (x rows, y rows), the edges on own's face lines (labels
        # 0–3; other cameras' are >= 4, fixed edges −1), and for each its cell (and piece) index
        tri_x: list[float] = []
        tri_y: list[float] = []
        tri_owner: list[int] = []
        seg_x: list[float] = []
        seg_y: list[float] = []
        seg_cell: list[int] = []
        seg_face: list[int] = []
        seg_scale: list[float] = []
        inv_count: list[float] = []
        for index, (v, labels, _, mask) in enumerate(cells):
            nv = len(v)
            x0, y0 = v[0]
            for j in range(1, nv - 1):
                (x1, y1), (x2, y2) = v[j], v[j + 1]
                tri_x += (x0, x1, x2)
                tri_y += (y0, y1, y2)
            tri_owner += [index] * (nv - 2)
            for j, label in enumerate(labels):
                if 0 <= label < 4:
                    (xa, ya), (xb, yb) = v[j], v[j + 1 if j + 1 < nv else 0]
                    seg_x += (xa, xb)
                    seg_y += (ya, yb)
                    seg_cell.append(index)
                    seg_face.append(label)
                    seg_scale.append(planar_inv[label])
            inv_count.append(1.0 / mask.bit_count())
        tri_cells = np.array(tri_owner, dtype=np.intp)
        pts, w, cell_of_point = triangles_points_xy(
            np.array(tri_x + tri_y).reshape(-1, 3), q.triangle_order, max_piece, tri_cells
        )
        interior = w.shape[0]
        has_edges = len(seg_face) > 0
        if has_edges:
            owners = np.array([seg_cell, seg_face], dtype=np.intp)
            bp, bw, seg_owner = segments_points_xy(
                np.array(seg_x + seg_y).reshape(-1, 2), q.segment_order, max_piece, owners, np.array(seg_scale)
            )
            face = seg_owner[1]
            pts = np.concatenate([pts, bp], axis=1)
            cell_of_point = np.concatenate([cell_of_point, seg_owner[0]])

        piece_of_point = None
        if not shared_phi:
            piece_of_point = np.array([c[2] for c in cells], dtype=np.intp)[cell_of_point]
        phi = self._phi(pts.T, piece_of_point)
        x, y = pts[0], pts[1]

        # K_j/‖q − p_j‖² per camera (rows) and point; the neighbours' sum only over the cameras seeing the
        # point's cell
        cam = np.array([[c.position[0] for c in cams], [c.position[1] for c in cams],
                        [c.position[2] ** 2 for c in cams], [c.gain for c in cams]])
        d2 = x - cam[0, :, None]
        d2 *= d2
        dy = y - cam[1, :, None]
        dy *= dy
        d2 += dy
        d2 += cam[2, :, None]
        info = cam[3, :, None] / d2
        if n > 1:
            # bit j of each point's cell mask: whether neighbour j sees it ((n − 1, P) of 0/1)
            members = (np.array([c[3] for c in cells])[cell_of_point] >> np.arange(1, n)[:, None]) & 1
            others_info = (members * info[1:]).sum(axis=0)
            others_info += y_inv
        else:
            others_info = np.full(len(x), y_inv)
        j_without = 1.0 / others_info
        others_info += info[0]
        j_s = 1.0 / others_info

        # interior: shares, and ∂J_S/∂p, ∂J_S/∂f through K_own/‖q − p‖²
        wphi = w * phi[:interior]
        js_in = j_s[:interior]
        share = wphi * np.array(inv_count)[cell_of_point[:interior]]  # 1/|S| weighted
        covered_mass = float(share.sum())
        covered_value = float(share @ (self.baseline - js_in))
        marginal_value = float(wphi @ (j_without[:interior] - js_in))
        d2_own = d2[0, :interior]
        ratio = js_in / d2_own
        common = wphi * (-2.0 * own.gain)
        common *= ratio
        common *= ratio  # −2 K φ w J_S² / ‖q − p‖⁴
        total = float(common.sum())
        sum_x, sum_y = (pts[:, :interior] @ common).tolist()
        px, py, pz = own.position
        grad = [sum_x - px * total, sum_y - py * total, -pz * total, 0.0, 0.0, 0.0,
                float(common @ d2_own) / own.focal_mm]

        if has_edges:
            # boundary: jump × φ × outward normal velocity (1/‖n_k,xy‖ is in the weights); per face first
            weight = bw * phi[interior:]
            weight *= j_s[interior:] - j_without[interior:]
            s0 = np.bincount(face, weight, minlength=4).tolist()
            sx = np.bincount(face, weight * x[interior:], minlength=4).tolist()
            sy = np.bincount(face, weight * y[interior:], minlength=4).tolist()
            for k, value in enumerate(_boundary_gradient(own.spec, own.state, own.normals, s0, sx, sy)):
                grad[k] += value
        return DroneTerms(np.array(grad), covered_value, marginal_value, covered_mass, len(cells), used)

    def covered_mass(self, footprints: Sequence[Polygon]) -> float:
        """∫ φ over the union of ``footprints`` within Q: the density-weighted covered mass, which the sum
        of every drone's ``covered_mass`` also is (each cell split 1/|S| between the |S| cameras that see
        it), without the cells and gradients (a simulation's monitor needs only this)."""
        union = shapely.union_all([f for f in footprints if not f.is_empty])
        if union.is_empty or not self._pieces:
            return 0.0
        tris: list[FloatArray] = []
        owner: list[int] = []
        for k, piece in enumerate(self._pieces):
            part = piece.polygon.intersection(union)
            if part.is_empty or part.area <= 0.0:
                continue
            polygons = [g for g in shapely.get_parts(part) if isinstance(g, Polygon) and g.area > 0.0]
            if not polygons:
                continue
            for tri in shapely.get_parts(shapely.constrained_delaunay_triangles(shapely.MultiPolygon(polygons))):
                tris.append(shapely.get_coordinates(tri)[:3])
                owner.append(k)
        if not tris:
            return 0.0
        return self._fine_integral(np.array(tris), np.array(owner, dtype=np.intp))

    def _mass_of_region(self) -> float:
        """∫_Q φ, finely (once per problem)."""
        if not self._pieces:
            return 0.0
        tris, tri_cell = fan_triangles(self._piece_cells)
        return self._fine_integral(tris, tri_cell)

    def _fine_integral(self, triangles: FloatArray, piece_of_triangle: NDArray[np.intp]) -> float:
        """∫ φ over triangles (T, 3, 2), each inside the density piece given for it: order 8, split to a
        quarter of the density's length scale (the reference accuracy of ∫_Q φ)."""
        scale = self.density.length_scale_m
        max_piece = 0.25 * scale if np.isfinite(scale) else np.inf
        pts, w, tri_index = triangles_points(triangles, 8, max_piece)
        return float(np.sum(w * self._phi(pts, piece_of_triangle[tri_index])))


def _world_normals(spec: CameraSpec, st: CameraState) -> list[tuple[float, float, float]]:
    """n_k = R_iᵀ e_k for the four faces, in plain floats (``face_normals(spec, f) @ rotation(...)``: a
    dozen 3 × 3 numpy products cost more than the arithmetic)."""
    cy, sy = math.cos(st.yaw_rad), math.sin(st.yaw_rad)
    cp, sp = math.cos(st.pan_rad), math.sin(st.pan_rad)
    ct, s_t = math.cos(st.tilt_rad), math.sin(st.tilt_rad)
    # M = R_pan R_yaw, then R_tilt M, then × R_flip = diag(1, −1, −1)
    m0 = (cy, sy, 0.0)
    m1 = (-cp * sy, cp * cy, sp)
    m2 = (sp * sy, -sp * cy, cp)
    r0 = (ct * m0[0] - s_t * m2[0], -(ct * m0[1] - s_t * m2[1]), -(ct * m0[2] - s_t * m2[2]))
    r1 = (m1[0], -m1[1], -m1[2])
    r2 = (s_t * m0[0] + ct * m2[0], -(s_t * m0[1] + ct * m2[1]), -(s_t * m0[2] + ct * m2[2]))
    f, ll, lw = st.focal_mm, spec.sensor_length_mm, spec.sensor_width_mm
    sl, sw = math.hypot(ll, 2 * f), math.hypot(lw, 2 * f)
    faces = ((0.0, 2 * f / sl, -ll / sl), (2 * f / sw, 0.0, -lw / sw), (0.0, -2 * f / sl, -ll / sl),
             (-2 * f / sw, 0.0, -lw / sw))
    return [(e0 * r0[0] + e1 * r1[0] + e2 * r2[0], e0 * r0[1] + e1 * r1[1] + e2 * r2[1],
             e0 * r0[2] + e1 * r1[2] + e2 * r2[2]) for e0, e1, e2 in faces]


def _dot(a: tuple[float, float, float], b: tuple[float, float, float]) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _boundary_gradient(
    spec: CameraSpec, st: CameraState, normals: list[tuple[float, float, float]], s0: list[float],
    sx: list[float], sy: list[float]
) -> list[float]:
    """The boundary term of ∂J/∂χ from per-face sums over own's face edges of weight (s0), weight·x (sx)
    and weight·y (sy), weight = jump × φ × quadrature weight / ‖n_k,xy‖ (docs/errata.md E6).

    With u_k = s0_k p − (sx_k, sy_k, 0): position Σ_k s0_k n_k; angle ψ Σ_k e_kᵀ (∂R/∂ψ) u_k; focal length
    Σ_k (∂e_k/∂f)ᵀ R u_k — the same sums as ``face_normals(spec, f) @ rotation_derivatives(...)`` and
    ``face_normal_focal_derivatives(...) @ rotation(...)`` dotted with u_k, written out in floats as
    trace(M A) with A = Σ_k e_k u_kᵀ (3 × 3 numpy products and their dozen calls cost more than this).
    """
    px, py, pz = st.x, st.y, st.z
    # u_k with R_flip = diag(1, −1, −1) applied, so the matrices below are R_i and ∂R_i/∂ψ without it
    u = [(s0[k] * px - sx[k], sy[k] - s0[k] * py, -s0[k] * pz) for k in range(4)]
    d02 = (u[0][0] - u[2][0], u[0][1] - u[2][1], u[0][2] - u[2][2])
    s02 = (u[0][0] + u[2][0], u[0][1] + u[2][1], u[0][2] + u[2][2])
    d13 = (u[1][0] - u[3][0], u[1][1] - u[3][1], u[1][2] - u[3][2])
    s13 = (u[1][0] + u[3][0], u[1][1] + u[3][1], u[1][2] + u[3][2])
    # the faces e_k = (0, α, −β), (γ, 0, −δ), (0, −α, −β), (−γ, 0, −δ) (camera.face_normals); their
    # f-derivatives (0, α', β'), (γ', 0, δ'), (0, −α', β'), (−γ', 0, δ') (face_normal_focal_derivatives)
    f, ll, lw = st.focal_mm, spec.sensor_length_mm, spec.sensor_width_mm
    sl, sw = math.hypot(ll, 2 * f), math.hypot(lw, 2 * f)
    alpha, beta, gamma, delta = 2 * f / sl, ll / sl, 2 * f / sw, lw / sw
    sl3, sw3 = (ll**2 + 4 * f**2) ** 1.5, (lw**2 + 4 * f**2) ** 1.5
    alpha_f, beta_f, gamma_f, delta_f = 2 * ll**2 / sl3, 4 * f * ll / sl3, 2 * lw**2 / sw3, 4 * f * lw / sw3
    # rows of A = Σ_k e_k u_kᵀ and of A_f = Σ_k (∂e_k/∂f) u_kᵀ
    a0 = (gamma * d13[0], gamma * d13[1], gamma * d13[2])
    a1 = (alpha * d02[0], alpha * d02[1], alpha * d02[2])
    a2 = (-beta * s02[0] - delta * s13[0], -beta * s02[1] - delta * s13[1], -beta * s02[2] - delta * s13[2])
    f0 = (gamma_f * d13[0], gamma_f * d13[1], gamma_f * d13[2])
    f1 = (alpha_f * d02[0], alpha_f * d02[1], alpha_f * d02[2])
    f2 = (beta_f * s02[0] + delta_f * s13[0], beta_f * s02[1] + delta_f * s13[1], beta_f * s02[2] + delta_f * s13[2])
    cy, sy_ = math.cos(st.yaw_rad), math.sin(st.yaw_rad)
    cp, sp = math.cos(st.pan_rad), math.sin(st.pan_rad)
    ct, s_t = math.cos(st.tilt_rad), math.sin(st.tilt_rad)
    # R_pan R_yaw rows m0, m1, m2; R = R_tilt (R_pan R_yaw) has rows (ct m0 − st m2, m1, st m0 + ct m2)
    m0, m1, m2 = (cy, sy_, 0.0), (-cp * sy_, cp * cy, sp), (sp * sy_, -sp * cy, cp)
    # trace(R_tilt M A) = M-row·(ct A0 + st A2) for row 0 … grouped: with P = ct a0 + st a2, Q = ct a2 − st a0
    pa = (ct * a0[0] + s_t * a2[0], ct * a0[1] + s_t * a2[1], ct * a0[2] + s_t * a2[2])
    qa = (ct * a2[0] - s_t * a0[0], ct * a2[1] - s_t * a0[1], ct * a2[2] - s_t * a0[2])
    # ∂(R_pan R_yaw)/∂yaw rows (−s, c, 0), (−cp c, −cp s, 0), (sp c, sp s, 0)
    g_yaw = _dot((-sy_, cy, 0.0), pa) + _dot((-cp * cy, -cp * sy_, 0.0), a1) + _dot((sp * cy, sp * sy_, 0.0), qa)
    # ∂(R_pan R_yaw)/∂pan rows 0, (sp s, −sp c, cp), (cp s, −cp c, −sp)
    g_pan = _dot((sp * sy_, -sp * cy, cp), a1) + _dot((cp * sy_, -cp * cy, -sp), qa)
    # ∂R_tilt/∂tilt (R_pan R_yaw) rows (−st m0 − ct m2, 0, ct m0 − st m2)
    g_tilt = _dot(m0, qa) - _dot(m2, pa)
    pf = (ct * f0[0] + s_t * f2[0], ct * f0[1] + s_t * f2[1], ct * f0[2] + s_t * f2[2])
    qf = (ct * f2[0] - s_t * f0[0], ct * f2[1] - s_t * f0[1], ct * f2[2] - s_t * f0[2])
    g_focal = _dot(m0, pf) + _dot(m1, f1) + _dot(m2, qf)
    out = [0.0, 0.0, 0.0, g_yaw, g_pan, g_tilt, g_focal]
    for k, (n0, n1, n2) in enumerate(normals):
        out[0] += s0[k] * n0
        out[1] += s0[k] * n1
        out[2] += s0[k] * n2
    return out


def _largest_polygon(geometry: shapely.geometry.base.BaseGeometry) -> Polygon:
    parts = [g for g in shapely.get_parts(geometry) if isinstance(g, Polygon)]
    return max(parts, key=lambda g: g.area) if parts else Polygon()
