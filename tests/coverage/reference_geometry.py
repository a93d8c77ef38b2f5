"""The cut-by-cut cell clipping the cost used before ``geometry.split_cells`` / ``clip_convex_raw``:
kept here as the readable reference those are tested against (same vertices, labels and order)."""

from __future__ import annotations

from companion.coverage.geometry import _AREA_EPS, ConvexCell, clip, signed_area


def split_by_line(
    cell: ConvexCell, a: tuple[float, float], b: float, label: int, s: list[float] | None = None
) -> tuple[ConvexCell | None, ConvexCell | None]:
    """(the part with a·q ≤ b, the part with a·q ≥ b) in one pass: ``clip`` with (a, b) and with (−a, −b).

    ``s`` may give a·v − b at the vertices when the caller has it already.
    """
    verts, labels = cell.vertices, cell.labels
    if s is None:
        ax, ay = a
        s = [ax * x + ay * y - b for x, y in verts]
    if max(s) <= 0.0:
        return cell, None
    if min(s) >= 0.0:
        return None, cell
    in_v: list[tuple[float, float]] = []
    in_l: list[int] = []
    out_v: list[tuple[float, float]] = []
    out_l: list[int] = []
    n = len(verts)
    for j in range(n):
        k = j + 1 if j + 1 < n else 0
        sp, sq = s[j], s[k]
        vj, lj = verts[j], labels[j]
        cross: tuple[float, float] | None = None
        if (sp <= 0.0 < sq) or (sq <= 0.0 < sp) or (sp >= 0.0 > sq) or (sq >= 0.0 > sp):
            t = sp / (sp - sq)
            qx, qy = verts[k]
            cross = (vj[0] + t * (qx - vj[0]), vj[1] + t * (qy - vj[1]))
        # the same vertices and labels as clip(cell, a, b, label) and clip(cell, -a, -b, label)
        if sp <= 0.0:
            in_v.append(vj)
            in_l.append(lj)
            if sq > 0.0:
                in_v.append(cross)  # type: ignore[arg-type]
                in_l.append(label)
        elif sq <= 0.0:
            in_v.append(cross)  # type: ignore[arg-type]
            in_l.append(lj)
        if sp >= 0.0:
            out_v.append(vj)
            out_l.append(lj)
            if sq < 0.0:
                out_v.append(cross)  # type: ignore[arg-type]
                out_l.append(label)
        elif sq >= 0.0:
            out_v.append(cross)  # type: ignore[arg-type]
            out_l.append(lj)
    inside = ConvexCell(tuple(in_v), tuple(in_l)) if len(in_v) >= 3 and signed_area(in_v) >= _AREA_EPS else None
    outside = ConvexCell(tuple(out_v), tuple(out_l)) if len(out_v) >= 3 and signed_area(out_v) >= _AREA_EPS else None
    return inside, outside


def _cutting(
    cell: ConvexCell, halfplanes: list[tuple[tuple[float, float], float, int]]
) -> list[tuple[tuple[tuple[float, float], float, int], list[float]]] | None:
    """The half-planes whose line crosses ``cell`` with their vertex values; None if the cell lies wholly
    outside one of them."""
    cutting = []
    verts = cell.vertices
    for halfplane in halfplanes:
        (ax, ay), b, _ = halfplane
        s = [ax * x + ay * y - b for x, y in verts]
        if min(s) >= 0.0:
            return None  # wholly outside one half-plane: the common case for far cells
        if max(s) > 0.0:
            cutting.append((halfplane, s))
    return cutting


def clip_convex(cell: ConvexCell, halfplanes: list[tuple[tuple[float, float], float, int]]) -> ConvexCell | None:
    """The part of ``cell`` inside the convex set ∩{a·q ≤ b} (None if empty)."""
    cutting = _cutting(cell, halfplanes)
    if cutting is None:
        return None
    rest: ConvexCell | None = cell
    for index, ((a, b, label), s) in enumerate(cutting):
        if rest is None:
            break
        rest = clip(rest, a, b, label) if index else split_by_line(rest, a, b, label, s)[0]
    return rest


def split_by_convex(
    cell: ConvexCell, halfplanes: list[tuple[tuple[float, float], float, int]]
) -> tuple[ConvexCell | None, list[ConvexCell]]:
    """Split ``cell`` into its part inside the convex set ∩{a·q ≤ b} and convex parts outside it."""
    cutting = _cutting(cell, halfplanes)
    if cutting is None:
        return None, [cell]
    outside: list[ConvexCell] = []
    rest: ConvexCell | None = cell
    for index, ((a, b, label), s) in enumerate(cutting):
        if rest is None:
            break
        # the first cut is on the cell itself: its vertex values are known
        rest, out_part = split_by_line(rest, a, b, label, None if index else s)
        if out_part is not None:
            outside.append(out_part)
    return rest, outside
