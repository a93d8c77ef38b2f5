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
    clip,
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
    """Per-camera geometry reused by every integral: half-planes, normals and their derivatives."""

    def __init__(self, camera: Camera, local_index: int, clip_box: ConvexCell) -> None:
        st, spec = camera.state, camera.spec
        self.position = st.position
        self.focal_mm = st.focal_mm
        self.gain = spec.information_gain(st.focal_mm)  # K
        r = rotation(st.yaw_rad, st.pan_rad, st.tilt_rad)
        e = face_normals(spec, st.focal_mm)
        self.normals_world = e @ r  # rows n_k = Rᵀ e_k
        self.planar_norms = np.hypot(self.normals_world[:, 0], self.normals_world[:, 1])
        offsets = self.normals_world @ self.position
        base = 4 * local_index
        self.halfplanes = [
            ((float(self.normals_world[k, 0]), float(self.normals_world[k, 1])), float(offsets[k]), base + k)
            for k in range(4)
        ]
        self._camera = camera
        self._face_normals = e
        self._rotation = r
        footprint: ConvexCell | None = clip_box if st.z > 0 else None
        for a, b, label in self.halfplanes:
            if footprint is None:
                break
            footprint = clip(footprint, a, b, label)
        self.footprint = footprint
        if footprint is not None:
            xs = [v[0] for v in footprint.vertices]
            ys = [v[1] for v in footprint.vertices]
            self.bbox: tuple[float, float, float, float] | None = (min(xs), min(ys), max(xs), max(ys))
        else:
            self.bbox = None

    @cached_property
    def angle_normals(self) -> FloatArray:
        """m_wk = (∂R/∂ψ_w)ᵀ e_k, shape (3, 4, 3): ∂h_k/∂ψ_w = m_wkᵀ (q − p). Only the own camera needs it."""
        st = self._camera.state
        return np.stack([self._face_normals @ dr for dr in rotation_derivatives(st.yaw_rad, st.pan_rad, st.tilt_rad)])

    @cached_property
    def focal_normals(self) -> FloatArray:
        """Rᵀ ∂e_k/∂f, shape (4, 3)."""
        return face_normal_focal_derivatives(self._camera.spec, self._camera.state.focal_mm) @ self._rotation

    def overlaps_bbox(self, other: _Prepared) -> bool:
        if self.bbox is None or other.bbox is None:
            return False
        a, b = self.bbox, other.bbox
        return a[0] <= b[2] and b[0] <= a[2] and a[1] <= b[3] and b[1] <= a[3]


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

    # -- public ------------------------------------------------------------------------------------
    def footprint(self, camera: Camera) -> Polygon:
        """B_i ∩ Q as a shapely polygon (empty if the camera sees none of Q)."""
        prep = _Prepared(camera, 0, self._clip_box)
        if prep.footprint is None:
            return Polygon()
        result = Polygon(prep.footprint.vertices).intersection(self.region)
        return result if isinstance(result, Polygon) else _largest_polygon(result)

    def drone_terms(self, own: Camera, neighbours: Sequence[Camera] = ()) -> DroneTerms:
        """Gradient and shares of one drone from its camera and its neighbours' (any; those whose
        footprints cannot overlap are skipped)."""
        own_prep = _Prepared(own, 0, self._clip_box)
        others: list[_Prepared] = []
        for n in neighbours:
            candidate = _Prepared(n, len(others) + 1, self._clip_box)
            if own_prep.overlaps_bbox(candidate):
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
            inside, _ = split_by_convex(self._piece_cells[int(piece_index)], own.halfplanes)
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

    def _information(self, cams: list[_Prepared], points: FloatArray) -> tuple[FloatArray, FloatArray]:
        """K_j/‖q − p_j‖² (P, n) and ‖q − p_j‖² (P, n)."""
        pos = np.array([c.position for c in cams])
        gains = np.array([c.gain for c in cams])
        dx = points[:, 0:1] - pos[None, :, 0]
        dy = points[:, 1:2] - pos[None, :, 1]
        d2 = dx * dx + dy * dy + pos[None, :, 2] ** 2
        return gains[None, :] / d2, d2

    def _integrate(self, cams: list[_Prepared], cells: list[tuple[ConvexCell, int, int]]) -> DroneTerms:
        grad = np.zeros(7)
        if not cells:
            return DroneTerms(grad, 0.0, 0.0, 0.0, 0)
        q = self.quadrature
        max_piece = self._max_piece(cams)
        y_inv = 1.0 / self.baseline
        n = len(cams)
        masks = np.array([m for _, _, m in cells], dtype=np.int64)
        membership = ((masks[:, None] >> np.arange(n)[None, :]) & 1).astype(float)  # (cells, n)
        piece_of_cell = np.array([p for _, p, _ in cells], dtype=np.intp)
        own = cams[0]

        # interior points, then the points on cell edges that lie on own's four face lines: evaluated
        # together so every numpy call runs once per tick
        tris, tri_cell = fan_triangles([c for c, _, _ in cells])
        pts, w, tri_index = triangles_points(tris, q.triangle_order, max_piece)
        interior = len(pts)
        starts, ends, faces, edge_cell = [], [], [], []
        for index, (cell, _, _) in enumerate(cells):
            v = cell.vertices
            for j, label in enumerate(cell.labels):
                if label != FIXED_EDGE and label < 4:
                    starts.append(v[j])
                    ends.append(v[(j + 1) % len(v)])
                    faces.append(label)
                    edge_cell.append(index)
        cell_of_point = tri_cell[tri_index]
        if starts:
            bp, bw, seg = segments_points(np.asarray(starts), np.asarray(ends), q.segment_order, max_piece)
            face = np.asarray(faces)[seg]
            pts = np.concatenate([pts, bp])
            cell_of_point = np.concatenate([cell_of_point, np.asarray(edge_cell)[seg]])

        phi = self._phi(pts, piece_of_cell[cell_of_point])
        info, d2 = self._information(cams, pts)
        mem = membership[cell_of_point]
        own_info = info[:, 0]
        others_info = np.einsum("ij,ij->i", mem[:, 1:], info[:, 1:])
        j_without = 1.0 / (y_inv + others_info)
        j_s = 1.0 / (y_inv + others_info + own_info)

        # interior: shares, and ∂J_S/∂p, ∂J_S/∂f through K_own/‖q − p‖²
        wphi = w * phi[:interior]
        js_in = j_s[:interior]
        count = mem[:interior].sum(axis=1)
        covered_value = float(wphi @ ((self.baseline - js_in) / count))
        marginal_value = float(wphi @ (j_without[:interior] - js_in))
        covered_mass = float(np.sum(wphi / count))
        d2_own = d2[:interior, 0]
        common = -wphi * js_in**2 * 2.0 * own.gain / d2_own**2
        px, py, pz = own.position
        grad[0] = common @ pts[:interior, 0] - px * common.sum()
        grad[1] = common @ pts[:interior, 1] - py * common.sum()
        grad[2] = -pz * common.sum()
        grad[6] = (common @ d2_own) / own.focal_mm

        if starts:
            # boundary: jump × φ × outward normal velocity; sum per face first
            jump = j_s[interior:] - j_without[interior:]
            weight = bw * phi[interior:] * jump / own.planar_norms[face]
            s0 = np.bincount(face, weight, minlength=4)
            sx = np.bincount(face, weight * bp[:, 0], minlength=4)
            sy = np.bincount(face, weight * bp[:, 1], minlength=4)
            grad[0:3] += s0 @ own.normals_world
            p = own.position
            for axis in range(3):
                m = own.angle_normals[axis]  # (4, 3)
                grad[3 + axis] += (m @ p) @ s0 - m[:, 0] @ sx - m[:, 1] @ sy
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


def _largest_polygon(geometry: shapely.geometry.base.BaseGeometry) -> Polygon:
    parts = [g for g in shapely.get_parts(geometry) if isinstance(g, Polygon)]
    return max(parts, key=lambda g: g.area) if parts else Polygon()
