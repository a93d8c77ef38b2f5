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
