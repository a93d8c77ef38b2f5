"""The part of a footprint outside Q (beyond the paper): its area and gradient, for the keep-inside option.

The paper's stated drawback is footprints leaving the region. The controller can add w·|B_i ∖ Q| (m²) to
J/Y; its gradient is taken by central differences of exact polygon areas (piecewise smooth, cheap: a
handful of shapely intersections per tick).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from shapely.geometry import Polygon, box

from companion.coverage.camera import CameraSpec, CameraState, ground_halfplanes
from companion.coverage.geometry import cell_from_polygon, clip

FloatArray = NDArray[np.float64]

#: central-difference steps per variable: ~5 cm of footprint motion at typical heights
_STEPS = np.array([0.05, 0.05, 0.05, 1e-3, 1e-3, 1e-3, 1e-3])


def unclipped_footprint(spec: CameraSpec, state: CameraState, region: Polygon) -> Polygon:
    """B_i itself (not ∩ Q), bounded by a box three times the size of Q when the view reaches the horizon."""
    if state.z <= 0:
        return Polygon()
    x0, y0, x1, y1 = region.bounds
    span = max(x1 - x0, y1 - y0, 1.0)
    cell = cell_from_polygon(box(x0 - span, y0 - span, x1 + span, y1 + span))
    a, b = ground_halfplanes(spec, state)
    clipped = cell
    for k in range(4):
        result = clip(clipped, (float(a[k, 0]), float(a[k, 1])), float(b[k]), k)
        if result is None:
            return Polygon()
        clipped = result
    return Polygon(clipped.vertices)


def outside_area_m2(spec: CameraSpec, state: CameraState, region: Polygon, margin_m: float = 0.0) -> float:
    """|B_i ∖ Q| in m², or with a margin |(B_i ⊕ margin) ∖ Q| (the footprint grown by ``margin_m``)."""
    fp = unclipped_footprint(spec, state, region)
    if fp.is_empty:
        return 0.0
    if margin_m > 0:
        fp = fp.buffer(margin_m, join_style="mitre")
    return float(fp.area - fp.intersection(region).area)


def outside_area_gradient(
    spec: CameraSpec, state: CameraState, region: Polygon, mask: NDArray[np.bool_], margin_m: float = 0.0
) -> tuple[float, FloatArray]:
    """(|(B_i ⊕ margin) ∖ Q|, its gradient per m, rad, mm) — only for the variables where ``mask`` is true.

    The margin makes the term start before the footprint itself reaches ∂Q, so a controller sees it coming.
    """
    area = outside_area_m2(spec, state, region, margin_m)
    grad = np.zeros(7)
    if area <= 0 and outside_area_m2(spec, state, region, margin_m + 1.0) <= 0:
        return area, grad
    chi = state.as_vector()
    for k in np.flatnonzero(mask):
        step = np.zeros(7)
        step[k] = _STEPS[k]
        up = outside_area_m2(spec, CameraState.from_vector(chi + step), region, margin_m)
        down = outside_area_m2(spec, CameraState.from_vector(chi - step), region, margin_m)
        grad[k] = (up - down) / (2 * _STEPS[k])
    return area, grad
