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


def triangles_points(
    triangles: FloatArray, order: int, max_piece_m: float
) -> tuple[FloatArray, FloatArray, NDArray[np.intp]]:
    """Quadrature points for many triangles.

    ``triangles`` has shape (T, 3, 2). Returns points (P, 2), weights (P,) (areas included) and, for
    each point, the index of its triangle.
    """
    if len(triangles) == 0:
        return np.empty((0, 2)), np.empty(0), np.empty(0, dtype=np.intp)
    a, b, c = triangles[:, 0], triangles[:, 1], triangles[:, 2]
    ab, ac = b - a, c - a
    area = 0.5 * np.abs(ab[:, 0] * ac[:, 1] - ab[:, 1] * ac[:, 0])
    longest = np.max(
        np.stack([np.hypot(*ab.T), np.hypot(*ac.T), np.hypot(*(c - b).T)]), axis=0
    )
    splits = np.maximum(1, np.ceil(longest / max_piece_m - 1e-9)).astype(int)
    out_p, out_w, out_i = [], [], []
    for m in np.unique(splits):
        idx = np.nonzero(splits == m)[0]
        ref, w = triangle_rule(order, int(m))
        pts = a[idx, None, :] + ref[None, :, 0:1] * ab[idx, None, :] + ref[None, :, 1:2] * ac[idx, None, :]
        out_p.append(pts.reshape(-1, 2))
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
    splits = np.maximum(1, np.ceil(length / max_piece_m - 1e-9)).astype(int)
    out_p, out_w, out_i = [], [], []
    for m in np.unique(splits):
        idx = np.nonzero(splits == m)[0]
        t, w = segment_rule(order, int(m))
        pts = starts[idx, None, :] + t[None, :, None] * d[idx, None, :]
        out_p.append(pts.reshape(-1, 2))
        out_w.append((length[idx, None] * w[None, :]).ravel())
        out_i.append(np.repeat(idx, len(w)))
    return np.concatenate(out_p), np.concatenate(out_w), np.concatenate(out_i)
