"""The batched ``drone_terms`` (all cells' points in one pass, float geometry) against a plain per-cell
reference built from the public geometry, quadrature and camera functions (numpy normals and derivatives)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from shapely.geometry import Polygon, box

from companion.coverage import (
    Camera,
    CameraSpec,
    CameraState,
    CoverageProblem,
    PolygonDensity,
    QuadratureSettings,
    RasterDensity,
)
from companion.coverage.camera import (
    face_normal_focal_derivatives,
    face_normals,
    ground_halfplanes,
    rotation,
    rotation_derivatives,
)
from companion.coverage.density import WeightedPolygon
from companion.coverage.geometry import (
    FIXED_EDGE,
    ConvexCell,
    cell_from_polygon,
    clip_convex_raw,
    fan_triangles,
    split_cells,
)
from companion.coverage.quadrature import segments_points, triangles_points

from .conftest import PAPER_DENSITY
from .reference_geometry import clip_convex, split_by_convex

SQUARE = box(-60, -60, 60, 60)
L_SHAPE = Polygon([(-60, -60), (60, -60), (60, 0), (0, 0), (0, 60), (-60, 60)])
CONTROL = QuadratureSettings(4, 4, 1.0, 1.0)


def _halfplanes(camera: Camera, local: int) -> list[tuple[tuple[float, float], float, int]]:
    a, b = ground_halfplanes(camera.spec, camera.state)
    return [((float(a[k, 0]), float(a[k, 1])), float(b[k]), 4 * local + k) for k in range(4)]


def reference_terms(problem: CoverageProblem, own: Camera, neighbours: list[Camera]) -> tuple[np.ndarray, float, int]:
    """(gradient, covered value, cell count), one cell at a time."""
    x0, y0, x1, y1 = problem.region.bounds
    span = max(x1 - x0, y1 - y0, 1.0)
    footprint = clip_convex(cell_from_polygon(box(x0 - span, y0 - span, x1 + span, y1 + span)), _halfplanes(own, 0))
    if footprint is None or own.state.z <= 0:
        return np.zeros(7), 0.0, 0
    others: list[Camera] = []
    for n in neighbours:
        if n.state.z > 0 and clip_convex(footprint, _halfplanes(n, len(others) + 1)) is not None:
            others.append(n)
    cams = [own, *others]
    cells = []
    for piece in problem.density.pieces(problem.region):
        inside = clip_convex(cell_from_polygon(piece.polygon), _halfplanes(own, 0))
        if inside is not None:
            cells.append((inside, piece.evaluate, 1))
    for local, other in enumerate(others, start=1):
        split = []
        for cell, evaluate, mask in cells:
            inside, outside = split_by_convex(cell, _halfplanes(other, local))
            if inside is not None:
                split.append((inside, evaluate, mask | (1 << local)))
            split.extend((o, evaluate, mask) for o in outside)
        cells = split

    q, st = problem.quadrature, own.state
    max_piece = min(q.density_fraction * problem.density.length_scale_m, q.height_fraction * min(c.state.z for c in cams))
    gains = [c.spec.information_gain(c.state.focal_mm) for c in cams]
    rot = rotation(st.yaw_rad, st.pan_rad, st.tilt_rad)
    faces = face_normals(own.spec, st.focal_mm)
    normals = faces @ rot
    angle_normals = np.stack([faces @ d for d in rotation_derivatives(st.yaw_rad, st.pan_rad, st.tilt_rad)])
    focal_normals = face_normal_focal_derivatives(own.spec, st.focal_mm) @ rot
    p = st.position

    def j_terms(points: np.ndarray, mask: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        d2 = [(points[:, 0] - c.state.x) ** 2 + (points[:, 1] - c.state.y) ** 2 + c.state.z**2 for c in cams]
        others_info = sum((gains[j] / d2[j] for j in range(1, len(cams)) if mask >> j & 1), np.zeros(len(points)))
        j_without = 1.0 / (1.0 / problem.baseline + others_info)
        return 1.0 / (1.0 / problem.baseline + others_info + gains[0] / d2[0]), j_without, d2[0]

    grad, covered = np.zeros(7), 0.0
    for cell, evaluate, mask in cells:
        count = bin(mask).count("1")
        tris, _ = fan_triangles([cell])
        pts, w, _ = triangles_points(tris, q.triangle_order, max_piece)
        wphi = w * evaluate(pts)
        j_s, _, d2 = j_terms(pts, mask)
        covered += float(wphi @ (problem.baseline - j_s)) / count
        common = -2.0 * gains[0] * wphi * j_s**2 / d2**2
        grad[0:2] += common @ (pts - p[:2])
        grad[2] += -p[2] * common.sum()
        grad[6] += common @ d2 / st.focal_mm
        verts = cell.vertices
        for j, label in enumerate(cell.labels):
            if label == FIXED_EDGE or label >= 4:
                continue
            start, end = np.array([verts[j]]), np.array([verts[(j + 1) % len(verts)]])
            bp, bw, _ = segments_points(start, end, q.segment_order, max_piece)
            j_s, j_without, _ = j_terms(bp, mask)
            weight = bw * evaluate(bp) * (j_s - j_without) / math.hypot(*normals[label, :2])
            rel = np.column_stack([bp, np.zeros(len(bp))]) - p  # q − p
            grad[0:3] += weight.sum() * normals[label]
            grad[3:6] += -(angle_normals[:, label] @ rel.T) @ weight
            grad[6] += -(focal_normals[label] @ rel.T) @ weight
    return grad, covered, len(cells)


def _random_cameras(seed: int, count: int) -> list[Camera]:
    rng = np.random.default_rng(seed)
    return [
        Camera(CameraSpec(), CameraState(rng.uniform(-45, 45), rng.uniform(-45, 45), rng.uniform(15, 80),
                                         rng.uniform(-np.pi, np.pi), rng.uniform(-1.35, 1.35), rng.uniform(-1.35, 1.35),
                                         rng.uniform(3, 30)))
        for _ in range(count)
    ]


def _bench_like(neighbours: int) -> list[Camera]:
    """The bench's configuration: one camera and neighbours around it, all overlapping it."""
    spec = CameraSpec()
    cams = [Camera(spec, CameraState(5.0, 20.0, 45.0, 0.4, 0.15, -0.1, 8.0))]
    for k in range(neighbours):
        angle = 2 * math.pi * k / max(neighbours, 1)
        cams.append(Camera(spec, CameraState(5 + 12 * math.cos(angle), 20 + 9 * math.sin(angle), 40 + 3 * k, 0.3 * k,
                                             0.1, 0.05, 7 + k % 3)))
    return cams


PROBLEMS = {
    "paper": CoverageProblem(box(-200, -200, 200, 200), PAPER_DENSITY, 1000.0),
    "paper-control": CoverageProblem(box(-200, -200, 200, 200), PAPER_DENSITY, 1000.0, CONTROL),
    "l-shape": CoverageProblem(L_SHAPE, PAPER_DENSITY, 1000.0),
    "polygons": CoverageProblem(
        SQUARE,
        PolygonDensity([WeightedPolygon(box(-30, -10, 20, 40), 1.0), WeightedPolygon(box(0, 0, 50, 20), 2.0)]),
        50.0,
    ),
    # 144 pieces: the STRtree lookup, and pieces with different evaluators
    "raster": CoverageProblem(
        SQUARE, RasterDensity(np.arange(144, dtype=float).reshape(12, 12) % 5, (-60, -60, 60, 60)), 50.0, CONTROL
    ),
}
CASES = [("paper", _bench_like(n)) for n in (0, 1, 4, 8)] + [("paper-control", _bench_like(n)) for n in (0, 4, 8)] + [
    (name, _random_cameras(seed, 1 + seed % 6)) for name in ("l-shape", "polygons", "raster") for seed in range(6)
]


@pytest.mark.parametrize(("problem", "cameras"), CASES)
def test_batched_terms_match_per_cell_reference(problem: str, cameras: list[Camera]) -> None:
    prob = PROBLEMS[problem]
    for i, own in enumerate(cameras):
        neighbours = cameras[:i] + cameras[i + 1 :]
        terms = prob.drone_terms(own, neighbours)
        grad, covered, cell_count = reference_terms(prob, own, neighbours)
        assert terms.cell_count == cell_count
        scale = max(float(np.abs(grad).max()), 1e-300)
        np.testing.assert_allclose(terms.gradient, grad, rtol=0, atol=1e-10 * scale)
        assert terms.covered_value == pytest.approx(covered, rel=1e-10, abs=1e-300)


def _halfplane_through(
    rng: np.random.Generator, point: tuple[float, float], label: int
) -> tuple[tuple[float, float], float, int]:
    angle = rng.uniform(0, 2 * np.pi)
    a = (math.cos(angle), math.sin(angle))
    return (a, a[0] * point[0] + a[1] * point[1], label)


@pytest.mark.parametrize("seed", range(40))
def test_split_cells_and_clip_raw_match_the_convex_cell_functions(seed: int) -> None:
    """Same vertices, labels and order as split_by_convex / clip_convex, also with lines through vertices."""
    rng = np.random.default_rng(seed)
    hull = shapely.convex_hull(shapely.multipoints(rng.uniform(-10, 10, (8, 2))))
    cell = cell_from_polygon(hull)
    cells = [(list(cell.vertices), list(cell.labels), 0, 1)]
    for step in range(4):
        # random lines, some exactly through current vertices (the sp == 0 branches)
        verts = [v for c in cells for v in c[0]]
        planes = []
        for k in range(4):
            if k % 2 and verts:
                planes.append(_halfplane_through(rng, verts[rng.integers(len(verts))], 4 * (step + 1) + k))
            else:
                planes.append(_halfplane_through(rng, tuple(rng.uniform(-6, 6, 2)), 4 * (step + 1) + k))
        expected = []
        for verts_, labels, piece, mask in cells:
            inside, outside = split_by_convex(ConvexCell(tuple(verts_), tuple(labels)), planes)
            if inside is not None:
                expected.append((inside.vertices, inside.labels, piece, mask | 2 << step))
            expected.extend((o.vertices, o.labels, piece, mask) for o in outside)
        got = split_cells(cells, planes, 2 << step)
        assert [(tuple(v), tuple(lab), p, m) for v, lab, p, m in got] == expected
        for verts_, labels, _, _ in cells:
            clipped = clip_convex(ConvexCell(tuple(verts_), tuple(labels)), planes)
            raw = clip_convex_raw(verts_, labels, planes)
            assert (raw is None) == (clipped is None)
            if raw is not None and clipped is not None:
                assert (tuple(raw[0]), tuple(raw[1])) == (clipped.vertices, clipped.labels)
        cells = got
