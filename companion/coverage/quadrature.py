"""Gauss quadrature on triangles and segments, vectorised over many of them.

A triangle rule is the collapsed (Duffy) tensor product of Gauss–Legendre rules, exact for polynomials
of degree 2n − 2 in the triangle. Long triangles and segments are split uniformly into m² (or m) pieces
so that no piece is longer than a length the caller chooses from the integrand's length scales.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


@lru_cache(maxsize=64)
def _gauss_legendre_unit(order: int) -> tuple[FloatArray, FloatArray]:
    nodes, weights = np.polynomial.legendre.leggauss(order)
    return (nodes + 1.0) / 2.0, weights / 2.0


@lru_cache(maxsize=64)
def triangle_rule(order: int, splits: int) -> tuple[FloatArray, FloatArray]:
    """Barycentric (ξ, η) points and weights summing to 1 on the reference triangle, split into splits²."""
    u, wu = _gauss_legendre_unit(order)
    uu, vv = np.meshgrid(u, u, indexing="ij")
    xi = uu.ravel()
    eta = (vv * (1.0 - uu)).ravel()
    w = (np.outer(wu, wu) * (1.0 - uu) * 2.0).ravel()  # ×2: reference triangle area is 1/2
    pieces_xi, pieces_eta = [], []
    m = splits
    for i in range(m):
        for j in range(m - i):
            # upright sub-triangle with corner (i, j)
            pieces_xi.append((i + xi) / m)
            pieces_eta.append((j + eta) / m)
            if i + j < m - 1:  # inverted sub-triangle
                pieces_xi.append((i + 1 - xi) / m)
                pieces_eta.append((j + 1 - eta) / m)
    count = len(pieces_xi)
    points = np.column_stack([np.concatenate(pieces_xi), np.concatenate(pieces_eta)])
    weights = np.tile(w, count) / count
    return points, weights


@lru_cache(maxsize=64)
def segment_rule(order: int, splits: int) -> tuple[FloatArray, FloatArray]:
    """Parameters t in [0, 1] and weights summing to 1, on a segment split into `splits` pieces."""
    t, w = _gauss_legendre_unit(order)
    ts = np.concatenate([(k + t) / splits for k in range(splits)])
    return ts, np.tile(w, splits) / splits


def splits_for(length_m: float, max_piece_m: float) -> int:
    """How many uniform pieces keep each piece no longer than max_piece_m (at least 1)."""
    return max(1, math.ceil(length_m / max_piece_m - 1e-9))


@lru_cache(maxsize=64)
def _triangle_basis(order: int, splits: int) -> tuple[FloatArray, FloatArray]:
    """[1, ξ, η] rows (3, R) of the split rule, and its weights: a point is [a, b − a, c − a] @ basis."""
    ref, w = triangle_rule(order, splits)
    return np.vstack([np.ones(len(ref)), ref[:, 0], ref[:, 1]]), w


def _split_counts(lengths: FloatArray, max_piece_m: float) -> NDArray[np.intp]:
    return np.maximum(1, np.ceil(lengths / max_piece_m - 1e-9)).astype(np.intp)


def triangles_points(
    triangles: FloatArray, order: int, max_piece_m: float
) -> tuple[FloatArray, FloatArray, NDArray[np.intp]]:
    """Quadrature points for many triangles.

    ``triangles`` has shape (T, 3, 2). Returns points (P, 2), weights (P,) (areas included) and, for
    each point, the index of its triangle. Points are matrix products of the vertices with the rule's
    [1, ξ, η] basis (one per coordinate), not broadcasts over a trailing axis of 2 (several times slower).
    """
    if len(triangles) == 0:
        return np.empty((0, 2)), np.empty(0), np.empty(0, dtype=np.intp)
    a = triangles[:, 0]
    ab, ac, bc = triangles[:, 1] - a, triangles[:, 2] - a, triangles[:, 2] - triangles[:, 1]
    area = 0.5 * np.abs(ab[:, 0] * ac[:, 1] - ab[:, 1] * ac[:, 0])
    longest = np.sqrt(np.maximum(np.maximum((ab * ab).sum(1), (ac * ac).sum(1)), (bc * bc).sum(1)))
    splits = _split_counts(longest, max_piece_m)
    cx = np.stack([a[:, 0], ab[:, 0], ac[:, 0]], axis=1)  # (T, 3)
    cy = np.stack([a[:, 1], ab[:, 1], ac[:, 1]], axis=1)
    groups = np.unique(splits)
    if len(groups) == 1:  # the common case: one rule for all
        basis, w = _triangle_basis(order, int(groups[0]))
        pts = np.empty((len(a) * len(w), 2))
        pts[:, 0] = (cx @ basis).ravel()
        pts[:, 1] = (cy @ basis).ravel()
        return pts, (area[:, None] * w[None, :]).ravel(), np.repeat(np.arange(len(a)), len(w))
    out_p, out_w, out_i = [], [], []
    for m in groups:
        idx = np.nonzero(splits == m)[0]
        basis, w = _triangle_basis(order, int(m))
        pts = np.empty((len(idx) * len(w), 2))
        pts[:, 0] = (cx[idx] @ basis).ravel()
        pts[:, 1] = (cy[idx] @ basis).ravel()
        out_p.append(pts)
        out_w.append((area[idx, None] * w[None, :]).ravel())
        out_i.append(np.repeat(idx, len(w)))
    return np.concatenate(out_p), np.concatenate(out_w), np.concatenate(out_i)


def segments_points(
    starts: FloatArray, ends: FloatArray, order: int, max_piece_m: float
) -> tuple[FloatArray, FloatArray, NDArray[np.intp]]:
    """Quadrature points for many segments (arc length included in the weights)."""
    if len(starts) == 0:
        return np.empty((0, 2)), np.empty(0), np.empty(0, dtype=np.intp)
    d = ends - starts
    length = np.hypot(d[:, 0], d[:, 1])
    splits = _split_counts(length, max_piece_m)
    out_p, out_w, out_i = [], [], []
    for m in np.unique(splits):
        idx = np.nonzero(splits == m)[0]
        t, w = segment_rule(order, int(m))
        pts = np.empty((len(idx) * len(t), 2))
        pts[:, 0] = (starts[idx, 0, None] + d[idx, 0, None] * t[None, :]).ravel()
        pts[:, 1] = (starts[idx, 1, None] + d[idx, 1, None] * t[None, :]).ravel()
        out_p.append(pts)
        out_w.append((length[idx, None] * w[None, :]).ravel())
        out_i.append(np.repeat(idx, len(w)))
    if len(out_p) == 1:
        return out_p[0], out_w[0], out_i[0]
    return np.concatenate(out_p), np.concatenate(out_w), np.concatenate(out_i)


@lru_cache(maxsize=64)
def _triangle_rule_rows(order: int, splits: int) -> tuple[FloatArray, FloatArray]:
    """The [1, ξ, η] basis (3, R) of the split rule and half its weights (×½ is exact: ½|cross| is the area)."""
    basis, w = _triangle_basis(order, splits)
    return basis, 0.5 * w


@lru_cache(maxsize=64)
def _segment_rule_rows(order: int, splits: int) -> tuple[FloatArray, FloatArray]:
    """The [1, t] basis (2, R) of the split segment rule and its weights."""
    t, w = segment_rule(order, splits)
    return np.vstack([np.ones(len(t)), t]), w


# a, b, c (columns of a (·, 3) vertex block) -> a, b − a, c − a, c − b: exact (±1 and 0 coefficients)
_TRIANGLE_DIFFERENCES = np.array([[1.0, -1.0, -1.0, 0.0], [0.0, 1.0, 0.0, -1.0], [0.0, 0.0, 1.0, 1.0]])
# start, end -> start, end − start
_SEGMENT_DIFFERENCES = np.array([[1.0, -1.0], [0.0, 1.0]])


def triangles_points_xy(
    vertices: FloatArray, order: int, max_piece_m: float, owner: NDArray[np.intp]
) -> tuple[FloatArray, FloatArray, NDArray[np.intp]]:
    """``triangles_points`` for the hot path, in a layout with fewer, larger numpy calls.

    ``vertices`` (2T, 3): rows 0..T−1 the x of each triangle's corners a, b, c, rows T..2T−1 their y.
    ``owner`` (T,) or (k, T): integer labels per triangle. Returns the points as coordinate rows (2, P)
    (x and y contiguous), the weights (P,) (areas included) and the owners per point ((P,) or (k, P)).
    The same points and weights as ``triangles_points`` up to rounding.
    """
    count = len(vertices) // 2
    d = vertices @ _TRIANGLE_DIFFERENCES  # (2T, 4): a, ab, ac, bc
    dx, dy = d[:count, 1:], d[count:, 1:]
    sq = dx * dx
    sq += dy * dy
    longest_sq = sq.max(axis=1)
    double_area = np.abs(dx[:, 0] * dy[:, 1] - dy[:, 0] * dx[:, 1])
    # the split count grows with the length: equal for the shortest and the longest means one rule for all
    # (the common case), decided on two floats instead of per triangle
    first = splits_for(math.sqrt(float(longest_sq.min())), max_piece_m)
    if first == splits_for(math.sqrt(float(longest_sq.max())), max_piece_m):
        basis, w = _triangle_rule_rows(order, first)
        pts = (d[:, :3] @ basis).reshape(2, -1)
        return pts, np.multiply.outer(double_area, w).ravel(), np.repeat(owner, len(w), axis=-1)
    splits = _split_counts(np.sqrt(longest_sq), max_piece_m)
    out_p, out_w, out_o = [], [], []
    for m in np.unique(splits):
        idx = np.nonzero(splits == m)[0]
        basis, w = _triangle_rule_rows(order, int(m))
        out_p.append((d[np.concatenate([idx, idx + count]), :3] @ basis).reshape(2, -1))
        out_w.append(np.multiply.outer(double_area[idx], w).ravel())
        out_o.append(np.repeat(owner[..., idx], len(w), axis=-1))
    return np.concatenate(out_p, axis=1), np.concatenate(out_w), np.concatenate(out_o, axis=-1)


def segments_points_xy(
    ends: FloatArray, order: int, max_piece_m: float, owner: NDArray[np.intp], scale: FloatArray
) -> tuple[FloatArray, FloatArray, NDArray[np.intp]]:
    """``segments_points`` in the layout of ``triangles_points_xy``: ``ends`` (2E, 2), rows 0..E−1 the x of
    each segment's start and end, rows E..2E−1 their y; weights = arc length × ``scale`` (E,) × rule weight."""
    count = len(ends) // 2
    d = ends @ _SEGMENT_DIFFERENCES  # (2E, 2): start, end − start
    length = np.hypot(d[:count, 1], d[count:, 1])
    first = splits_for(float(length.min()), max_piece_m)
    if first == splits_for(float(length.max()), max_piece_m):
        basis, w = _segment_rule_rows(order, first)
        pts = (d @ basis).reshape(2, -1)
        return pts, np.multiply.outer(length * scale, w).ravel(), np.repeat(owner, len(w), axis=-1)
    splits = _split_counts(length, max_piece_m)
    length *= scale
    out_p, out_w, out_o = [], [], []
    for m in np.unique(splits):
        idx = np.nonzero(splits == m)[0]
        basis, w = _segment_rule_rows(order, int(m))
        out_p.append((d[np.concatenate([idx, idx + count])] @ basis).reshape(2, -1))
        out_w.append(np.multiply.outer(length[idx], w).ravel())
        out_o.append(np.repeat(owner[..., idx], len(w), axis=-1))
    return np.concatenate(out_p, axis=1), np.concatenate(out_w), np.concatenate(out_o, axis=-1)
