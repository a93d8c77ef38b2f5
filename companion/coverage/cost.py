"""The coverage cost J (eq. 13) and its analytic gradient (Theorem 1, corrected per ERRATA 1–6).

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
four face lines (ERRATA 6: only those segments, split where other cameras' edges cross, jump
J_S − J_{S∖i}); edges on ∂Q or on density-piece edges do not move and contribute nothing.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import shapely
from numpy.typing import NDArray
from shapely.geometry import Polygon, box
from shapely.strtree import STRtree

from companion.coverage.camera import (
    CameraSpec,
    CameraState,
    face_normal_focal_derivatives,
    face_normals,
    rotation,
    rotation_derivatives,
)
from companion.coverage.density import DensityMap
from companion.coverage.geometry import (
    FIXED_EDGE,
    ConvexCell,
    cell_from_polygon,
    clip_convex,
    fan_triangles,
    split_by_convex,
)
from companion.coverage.quadrature import segments_points, triangles_points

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
    ``covered_mass``: its 1/|S|-weighted share of ∫_{∪B} φ.
    """

    gradient: FloatArray
    covered_value: float
    marginal_value: float
    covered_mass: float
    cell_count: int


class _Prepared:
    """Per-camera geometry reused by every integral: half-planes, normals and their derivatives.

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
        self._normals = normals
        self._camera = camera
        self.footprint: ConvexCell | None = None
        self.bbox: tuple[float, float, float, float] | None = None
        if with_footprint and st.z > 0:
            self.footprint = clip_convex(clip_box, self.halfplanes)
            if self.footprint is not None:
                xs = [v[0] for v in self.footprint.vertices]
                ys = [v[1] for v in self.footprint.vertices]
                self.bbox = (min(xs), min(ys), max(xs), max(ys))

    @cached_property
    def normals_world(self) -> FloatArray:
        """Rows n_k = Rᵀ e_k, shape (4, 3). Only the own camera needs the arrays."""
        return np.array(self._normals)

    @cached_property
    def planar_norms(self) -> FloatArray:
        """‖n_k,xy‖, shape (4,)."""
        return np.hypot(self.normals_world[:, 0], self.normals_world[:, 1])

    @cached_property
    def _rotation(self) -> FloatArray:
        st = self._camera.state
        return rotation(st.yaw_rad, st.pan_rad, st.tilt_rad)

    @cached_property
    def _face_normals(self) -> FloatArray:
        return face_normals(self._camera.spec, self._camera.state.focal_mm)

    def overlaps(self, other: _Prepared) -> bool:
        """Whether other's footprint meets this one's (which must have been computed)."""
        if self.footprint is None or other.position[2] <= 0.0:
            return False
        return clip_convex(self.footprint, other.halfplanes) is not None

    @cached_property
    def angle_normals(self) -> FloatArray:
        """m_wk = (∂R/∂ψ_w)ᵀ e_k, shape (3, 4, 3): ∂h_k/∂ψ_w = m_wkᵀ (q − p). Only the own camera needs it."""
        st = self._camera.state
        return np.stack([self._face_normals @ dr for dr in rotation_derivatives(st.yaw_rad, st.pan_rad, st.tilt_rad)])

    @cached_property
    def focal_normals(self) -> FloatArray:
        """Rᵀ ∂e_k/∂f, shape (4, 3)."""
        return face_normal_focal_derivatives(self._camera.spec, self._camera.state.focal_mm) @ self._rotation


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
        evaluators = {id(p.evaluate) for p in self._pieces}
        self._shared_evaluator = self._pieces[0].evaluate if len(evaluators) == 1 else None
        x0, y0, x1, y1 = region.bounds
        span = max(x1 - x0, y1 - y0, 1.0)
        self._clip_box = cell_from_polygon(box(x0 - span, y0 - span, x1 + span, y1 + span))
        self.density_mass = self._mass_of_region()
        self._last_footprint: tuple[Camera, Polygon] | None = None

    # -- public ------------------------------------------------------------------------------------
    def footprint(self, camera: Camera) -> Polygon:
        """B_i ∩ Q as a shapely polygon (empty if the camera sees none of Q)."""
        last = self._last_footprint
        if last is not None and last[0] == camera:  # a tick asks twice: to publish it and in the controller
            return last[1]
        prep = _Prepared(camera, 0, self._clip_box)
        if prep.footprint is None:
            result: Polygon = Polygon()
        else:
            inter = Polygon(prep.footprint.vertices).intersection(self.region)
            result = inter if isinstance(inter, Polygon) else _largest_polygon(inter)
        self._last_footprint = (camera, result)
        return result

    def drone_terms(self, own: Camera, neighbours: Sequence[Camera] = ()) -> DroneTerms:
        """Gradient and shares of one drone from its camera and its neighbours' (any; those whose
        footprints cannot overlap are skipped)."""
        own_prep = _Prepared(own, 0, self._clip_box)
        others: list[_Prepared] = []
        for n in neighbours:
            candidate = _Prepared(n, len(others) + 1, self._clip_box, with_footprint=False)
            if own_prep.overlaps(candidate):
                others.append(candidate)
        cams = [own_prep, *others]
        cells = self._cells(own_prep, others)
        return self._integrate(cams, cells)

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
    def _cells(self, own: _Prepared, others: list[_Prepared]) -> list[tuple[ConvexCell, int, int]]:
        """Cells of own's footprint: (cell, density piece index, bit mask of local cameras seeing it)."""
        if own.bbox is None or self._tree is None:
            return []
        cells: list[tuple[ConvexCell, int, int]] = []
        for piece_index in self._tree.query(box(*own.bbox)):
            inside = clip_convex(self._piece_cells[int(piece_index)], own.halfplanes)
            if inside is not None:
                cells.append((inside, int(piece_index), 1))
        for local, other in enumerate(others, start=1):
            bit = 1 << local
            split: list[tuple[ConvexCell, int, int]] = []
            for cell, piece_index, mask in cells:
                inside, outside = split_by_convex(cell, other.halfplanes)
                if inside is not None:
                    split.append((inside, piece_index, mask | bit))
                split.extend((o, piece_index, mask) for o in outside)
            cells = split
        return cells

    # -- integrals -----------------------------------------------------------------------------------
    def _max_piece(self, cams: list[_Prepared]) -> float:
        q = self.quadrature
        return min(
            q.density_fraction * self.density.length_scale_m,
            q.height_fraction * min(float(c.position[2]) for c in cams),
        )

    def _phi(self, points: FloatArray, piece_of_point: NDArray[np.intp]) -> FloatArray:
        if self._shared_evaluator is not None:
            return self._shared_evaluator(points)
        phi = np.empty(len(points))
        evaluators: dict[int, list[int]] = {}
        for piece in np.unique(piece_of_point):
            evaluators.setdefault(id(self._pieces[piece].evaluate), []).append(int(piece))
        for pieces in evaluators.values():
            sel = np.isin(piece_of_point, pieces)
            phi[sel] = self._pieces[pieces[0]].evaluate(points[sel])
        return phi

    def _information(self, cams: list[_Prepared], x: FloatArray, y: FloatArray) -> tuple[FloatArray, FloatArray]:
        """K_j/‖q − p_j‖² (n, P) and ‖q − p_j‖² (n, P): cameras along rows, so every broadcast is along
        contiguous rows (a (P, 1) − (1, n) layout is several times slower)."""
        pos = np.array([c.position for c in cams])
        gains = np.array([c.gain for c in cams])
        dx = x[None, :] - pos[:, 0, None]
        dy = y[None, :] - pos[:, 1, None]
        d2 = dx * dx
        d2 += dy * dy
        d2 += (pos[:, 2] ** 2)[:, None]
        return gains[:, None] / d2, d2

    def _integrate(self, cams: list[_Prepared], cells: list[tuple[ConvexCell, int, int]]) -> DroneTerms:
        grad = np.zeros(7)
        if not cells:
            return DroneTerms(grad, 0.0, 0.0, 0.0, 0)
        q = self.quadrature
        max_piece = self._max_piece(cams)
        y_inv = 1.0 / self.baseline
        n = len(cams)
        masks = [m for _, _, m in cells]
        membership = np.array([[(m >> j) & 1 for m in masks] for j in range(n)], dtype=float)  # (n, cells)
        count_of_cell = membership.sum(axis=0)
        piece_of_cell = np.array([p for _, p, _ in cells], dtype=np.intp)
        own = cams[0]

        # interior points, then the points on cell edges that lie on own's four face lines: evaluated
        # together so every numpy call runs once per tick
        tris, tri_cell, starts, ends, faces, edge_cell = _cell_arrays([c for c, _, _ in cells])
        pts, w, tri_index = triangles_points(tris, q.triangle_order, max_piece)
        interior = len(pts)
        cell_of_point = tri_cell[tri_index]
        has_edges = len(starts) > 0
        if has_edges:
            bp, bw, seg = segments_points(starts, ends, q.segment_order, max_piece)
            face = faces[seg]
            pts = np.concatenate([pts, bp])
            cell_of_point = np.concatenate([cell_of_point, edge_cell[seg]])

        phi = self._phi(pts, piece_of_cell[cell_of_point])
        x, y = pts[:, 0].copy(), pts[:, 1].copy()
        info, d2 = self._information(cams, x, y)
        own_info = info[0]
        if n > 1:
            others_info = np.einsum("jp,jp->p", np.take(membership[1:], cell_of_point, axis=1), info[1:])
        else:
            others_info = np.zeros(len(x))
        j_without = 1.0 / (y_inv + others_info)
        j_s = 1.0 / (y_inv + others_info + own_info)

        # interior: shares, and ∂J_S/∂p, ∂J_S/∂f through K_own/‖q − p‖²
        wphi = w * phi[:interior]
        js_in = j_s[:interior]
        count = count_of_cell[cell_of_point[:interior]]
        covered_value = float(wphi @ ((self.baseline - js_in) / count))
        marginal_value = float(wphi @ (j_without[:interior] - js_in))
        covered_mass = float(np.sum(wphi / count))
        d2_own = d2[0, :interior]
        common = -wphi * js_in**2 * 2.0 * own.gain / d2_own**2
        px, py, pz = own.position
        total = common.sum()
        grad[0] = common @ x[:interior] - px * total
        grad[1] = common @ y[:interior] - py * total
        grad[2] = -pz * total
        grad[6] = (common @ d2_own) / own.focal_mm

        if has_edges:
            # boundary: jump × φ × outward normal velocity; sum per face first
            jump = j_s[interior:] - j_without[interior:]
            weight = bw * phi[interior:] * jump / own.planar_norms[face]
            s0 = np.bincount(face, weight, minlength=4)
            sx = np.bincount(face, weight * x[interior:], minlength=4)
            sy = np.bincount(face, weight * y[interior:], minlength=4)
            grad[0:3] += s0 @ own.normals_world
            p = np.asarray(own.position)
            m = own.angle_normals  # (3 angles, 4 faces, 3)
            grad[3:6] += (m @ p) @ s0 - m[:, :, 0] @ sx - m[:, :, 1] @ sy
            mf = own.focal_normals
            grad[6] += (mf @ p) @ s0 - mf[:, 0] @ sx - mf[:, 1] @ sy
        return DroneTerms(grad, covered_value, marginal_value, covered_mass, len(cells))

    def _mass_of_region(self) -> float:
        """∫_Q φ, finely (once per problem)."""
        if not self._pieces:
            return 0.0
        tris, tri_cell = fan_triangles(self._piece_cells)
        scale = self.density.length_scale_m
        max_piece = 0.25 * scale if np.isfinite(scale) else np.inf
        pts, w, tri_index = triangles_points(tris, 8, max_piece)
        return float(np.sum(w * self._phi(pts, tri_cell[tri_index])))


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


def _cell_arrays(
    cells: list[ConvexCell],
) -> tuple[FloatArray, NDArray[np.intp], FloatArray, FloatArray, NDArray[np.intp], NDArray[np.intp]]:
    """The cells' fan triangles (T, 3, 2) with their cell index, and their edges on the own camera's four
    face lines (labels 0–3; other cameras' faces are >= 4): starts, ends (E, 2), face label and cell index.
    Built as flat lists of floats, converted once (nested tuples convert several times slower)."""
    tri: list[float] = []
    tri_cell: list[int] = []
    edge: list[float] = []
    faces: list[int] = []
    edge_cell: list[int] = []
    for index, cell in enumerate(cells):
        v, labels = cell.vertices, cell.labels
        nv = len(v)
        x0, y0 = v[0]
        for j in range(1, nv - 1):
            tri.extend((x0, y0, *v[j], *v[j + 1]))
        tri_cell.extend([index] * (nv - 2))
        for j, label in enumerate(labels):
            if label != FIXED_EDGE and label < 4:
                edge.extend((*v[j], *v[j + 1 if j + 1 < nv else 0]))
                faces.append(label)
                edge_cell.append(index)
    edges = np.array(edge, dtype=float).reshape(-1, 2, 2)
    return (np.array(tri, dtype=float).reshape(-1, 3, 2), np.array(tri_cell, dtype=np.intp), edges[:, 0],
            edges[:, 1], np.array(faces, dtype=np.intp), np.array(edge_cell, dtype=np.intp))


def _largest_polygon(geometry: shapely.geometry.base.BaseGeometry) -> Polygon:
    parts = [g for g in shapely.get_parts(geometry) if isinstance(g, Polygon)]
    return max(parts, key=lambda g: g.area) if parts else Polygon()
