"""Convex polygons with labelled edges, clipped by half-planes.

The coverage integrals live on *cells*: convex pieces of the region seen by one fixed set of cameras.
Cells are cut out of convex pieces of Q by the cameras' half-planes, and every edge remembers which line
made it (a camera's face k, or the region's own boundary), so that the gradient's boundary integrals can
run over exactly the edges where a camera's footprint boundary lies.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import shapely
from numpy.typing import NDArray
from shapely.geometry import Polygon

FloatArray = NDArray[np.float64]

#: Edge label of a boundary that does not move with any camera (∂Q, a density piece's edge).
FIXED_EDGE = -1

_AREA_EPS = 1e-10


@dataclass(frozen=True)
class ConvexCell:
    """A convex polygon, counter-clockwise; ``labels[j]`` names the line of the edge vertices[j] -> [j+1].

    Labels are ``4 * camera + face`` for a camera's face (0–3), or FIXED_EDGE.
    """

    vertices: tuple[tuple[float, float], ...]
    labels: tuple[int, ...]


def clip(cell: ConvexCell, a: tuple[float, float], b: float, label: int) -> ConvexCell | None:
    """The part of ``cell`` with a·q ≤ b (None if empty). New edges along the line get ``label``."""
    ax, ay = a
    verts = cell.vertices
    s = [ax * x + ay * y - b for x, y in verts]
    if max(s) <= 0.0:
        return cell
    if min(s) >= 0.0:
        return None
    out_v: list[tuple[float, float]] = []
    out_l: list[int] = []
    n = len(verts)
    for j in range(n):
        k = j + 1 if j + 1 < n else 0
        sp, sq = s[j], s[k]
        if sp <= 0.0:
            out_v.append(verts[j])
            out_l.append(cell.labels[j])
            if sq > 0.0:
                t = sp / (sp - sq)
                px, py = verts[j]
                qx, qy = verts[k]
                out_v.append((px + t * (qx - px), py + t * (qy - py)))
                out_l.append(label)
        elif sq <= 0.0:
            t = sp / (sp - sq)
            px, py = verts[j]
            qx, qy = verts[k]
            out_v.append((px + t * (qx - px), py + t * (qy - py)))
            out_l.append(cell.labels[j])
    if len(out_v) < 3 or signed_area(out_v) < _AREA_EPS:
        return None
    return ConvexCell(tuple(out_v), tuple(out_l))


def signed_area(verts: Sequence[tuple[float, float]]) -> float:
    """Signed area of a ring (not closed; positive counter-clockwise), m² for metre vertices."""
    # the shoelace sum in edge order 0→1, 1→2, …, n−1→0 (without an index modulo per edge)
    total = 0.0
    x0, y0 = px, py = verts[0]
    for x1, y1 in verts[1:]:
        total += px * y1 - x1 * py
        px, py = x1, y1
    total += px * y0 - x0 * py
    return 0.5 * total


#: A cell in the form the cost's hot path uses: (vertices, labels, density piece index, camera bit mask), the
#: vertices and labels as in ConvexCell, as lists (a frozen dataclass per intermediate cell costs ≈ 1 µs).
RawCell = tuple[list[tuple[float, float]], list[int], int, int]
HalfPlane = tuple[tuple[float, float], float, int]


def clip_convex_raw(
    verts: list[tuple[float, float]], labels: list[int], halfplanes: list[HalfPlane]
) -> tuple[list[tuple[float, float]], list[int]] | None:
    """The part of the cell inside the convex set ∩{a·q ≤ b}: the same vertices and labels as clipping it by
    each crossing half-plane in turn with ``clip``, or None if empty."""
    cutting = []
    for (ax, ay), b, label in halfplanes:
        s = [ax * x + ay * y - b for x, y in verts]
        if min(s) >= 0.0:
            return None
        if max(s) > 0.0:
            cutting.append((ax, ay, b, label, s))
    for index, (ax, ay, b, label, s) in enumerate(cutting):
        if index:  # later cuts act on what the earlier ones left
            s = [ax * x + ay * y - b for x, y in verts]
            if max(s) <= 0.0:
                continue
            if min(s) >= 0.0:
                return None
        new_v: list[tuple[float, float]] = []
        new_l: list[int] = []
        n = len(verts)
        for j in range(n):
            k = j + 1 if j + 1 < n else 0
            sp, sq = s[j], s[k]
            if sp <= 0.0:
                new_v.append(verts[j])
                new_l.append(labels[j])
                if sq > 0.0:
                    t = sp / (sp - sq)
                    (px, py), (qx, qy) = verts[j], verts[k]
                    new_v.append((px + t * (qx - px), py + t * (qy - py)))
                    new_l.append(label)
            elif sq <= 0.0:
                t = sp / (sp - sq)
                (px, py), (qx, qy) = verts[j], verts[k]
                new_v.append((px + t * (qx - px), py + t * (qy - py)))
                new_l.append(labels[j])
        if len(new_v) < 3 or signed_area(new_v) < _AREA_EPS:
            return None
        verts, labels = new_v, new_l
    return verts, labels


def split_cells(cells: list[RawCell], halfplanes: list[HalfPlane], bit: int) -> list[RawCell]:
    """Every cell split by one more camera's convex set ∩{a·q ≤ b}, in one function (no per-cut calls or
    dataclasses): the inside part first with ``bit`` added to its mask, then the outside parts, one per
    crossing half-plane in turn. (``tests/coverage/reference_geometry.py`` keeps the cut-by-cut version it
    is tested against.)"""
    result: list[RawCell] = []
    append = result.append
    for cell in cells:
        verts, labels, piece, mask = cell
        cutting = []
        for (ax, ay), b, label in halfplanes:
            s = [ax * x + ay * y - b for x, y in verts]
            if min(s) >= 0.0:
                break  # wholly outside one half-plane: the cell stays as it is
            if max(s) > 0.0:
                cutting.append((ax, ay, b, label, s))
        else:
            outside: list[RawCell] = []
            inside_left = True  # (verts, labels) is what is still inside every cut so far
            for index, (ax, ay, b, label, s) in enumerate(cutting):
                if index:
                    s = [ax * x + ay * y - b for x, y in verts]
                    if max(s) <= 0.0:
                        continue
                    if min(s) >= 0.0:
                        outside.append((verts, labels, piece, mask))
                        inside_left = False
                        break
                in_v: list[tuple[float, float]] = []
                in_l: list[int] = []
                out_v: list[tuple[float, float]] = []
                out_l: list[int] = []
                n = len(verts)
                for j in range(n):
                    k = j + 1 if j + 1 < n else 0
                    sp, sq = s[j], s[k]
                    vj, lj = verts[j], labels[j]
                    # the cases of split_by_line, by the sign of sp
                    if sp < 0.0:
                        in_v.append(vj)
                        in_l.append(lj)
                        if sq >= 0.0:
                            t = sp / (sp - sq)
                            qx, qy = verts[k]
                            cross = (vj[0] + t * (qx - vj[0]), vj[1] + t * (qy - vj[1]))
                            if sq > 0.0:
                                in_v.append(cross)
                                in_l.append(label)
                            out_v.append(cross)
                            out_l.append(lj)
                    elif sp > 0.0:
                        out_v.append(vj)
                        out_l.append(lj)
                        if sq <= 0.0:
                            t = sp / (sp - sq)
                            qx, qy = verts[k]
                            cross = (vj[0] + t * (qx - vj[0]), vj[1] + t * (qy - vj[1]))
                            in_v.append(cross)
                            in_l.append(lj)
                            if sq < 0.0:
                                out_v.append(cross)
                                out_l.append(label)
                    else:  # on the line: in both parts; the crossing point is the vertex itself
                        in_v.append(vj)
                        in_l.append(lj)
                        out_v.append(vj)
                        out_l.append(lj)
                        if sq != 0.0:
                            t = sp / (sp - sq)
                            qx, qy = verts[k]
                            cross = (vj[0] + t * (qx - vj[0]), vj[1] + t * (qy - vj[1]))
                            if sq > 0.0:
                                in_v.append(cross)
                                in_l.append(label)
                            else:
                                out_v.append(cross)
                                out_l.append(label)
                if len(out_v) >= 3 and signed_area(out_v) >= _AREA_EPS:
                    outside.append((out_v, out_l, piece, mask))
                if len(in_v) < 3 or signed_area(in_v) < _AREA_EPS:
                    inside_left = False
                    break
                verts, labels = in_v, in_l
            if inside_left:
                append((verts, labels, piece, mask | bit))
            result.extend(outside)
            continue
        append(cell)
    return result


def cell_from_polygon(polygon: Polygon) -> ConvexCell:
    """A convex shapely polygon as a ConvexCell with fixed edges."""
    coords = list(shapely.geometry.polygon.orient(polygon, 1.0).exterior.coords)[:-1]
    verts = tuple((float(x), float(y)) for x, y in coords)
    return ConvexCell(verts, (FIXED_EDGE,) * len(verts))


def is_convex(polygon: Polygon) -> bool:
    """True for a non-empty polygon without holes whose area is its convex hull's (to 1e-9)."""
    return (not polygon.is_empty and not polygon.interiors
            and abs(polygon.convex_hull.area - polygon.area) <= 1e-9 * max(polygon.area, 1.0))


def convex_pieces(polygon: Polygon) -> list[Polygon]:
    """A simple polygon as convex pieces: itself if convex, else its constrained Delaunay triangles."""
    if polygon.is_empty:
        return []
    if is_convex(polygon):
        return [polygon]
    triangles = shapely.constrained_delaunay_triangles(polygon)
    return [t for t in shapely.get_parts(triangles) if t.area > _AREA_EPS]


def fan_triangles(cells: list[ConvexCell]) -> tuple[FloatArray, NDArray[np.intp]]:
    """Fan triangulation of convex cells: triangles (T, 3, 2) and the cell index of each."""
    tris: list[tuple[tuple[float, float], ...]] = []
    owner: list[int] = []
    for index, cell in enumerate(cells):
        v = cell.vertices
        for j in range(1, len(v) - 1):
            tris.append((v[0], v[j], v[j + 1]))
            owner.append(index)
    if not tris:
        return np.empty((0, 3, 2)), np.empty(0, dtype=np.intp)
    return np.asarray(tris, dtype=float), np.asarray(owner, dtype=np.intp)
