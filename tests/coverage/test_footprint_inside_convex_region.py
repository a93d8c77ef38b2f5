"""``CoverageProblem.footprint`` skips the overlay when B_i lies inside a convex Q: same polygon either way;
``footprint_vertices`` gives its ring, asked before or after the polygon."""

from __future__ import annotations

import math

from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import Polygon, box

from companion.coverage.camera import CameraSpec, CameraState
from companion.coverage.cost import Camera, CoverageProblem, _largest_polygon
from tests.controller.helpers import DENSITY

REGIONS = {
    "box": box(-60, -50, 70, 40),
    "quadrilateral": Polygon([(-80, -60), (90, -40), (60, 70), (-70, 50)]),
    "non-convex": Polygon([(-80, -60), (90, -60), (90, 70), (0, 0), (-80, 70)]),
}
PROBLEMS = {name: CoverageProblem(region, DENSITY, 1000.0) for name, region in REGIONS.items()}


@settings(max_examples=150, deadline=None)
@given(
    name=st.sampled_from(sorted(REGIONS)),
    x=st.floats(-70, 70), y=st.floats(-60, 60), z=st.floats(8, 60), yaw=st.floats(-math.pi, math.pi),
    pan=st.floats(-0.7, 0.7), tilt=st.floats(-0.7, 0.7), focal=st.floats(4, 20),
)
def test_footprint_is_b_intersect_q_with_or_without_the_overlay(
    name: str, x: float, y: float, z: float, yaw: float, pan: float, tilt: float, focal: float
) -> None:
    problem = PROBLEMS[name]
    camera = Camera(CameraSpec(), CameraState(x, y, z, yaw, pan, tilt, focal))
    problem._last_footprint = None
    fast = problem.footprint(camera)
    vertices = problem._footprint_unclipped(camera)
    reference = Polygon(vertices).intersection(REGIONS[name]) if vertices else Polygon()
    if not isinstance(reference, Polygon):  # a non-convex Q can cut B_i in two: the largest piece is kept
        reference = _largest_polygon(reference)
    assert fast.is_empty == reference.is_empty
    if not fast.is_empty:
        assert fast.symmetric_difference(reference).area <= 1e-9 * max(reference.area, 1.0)
        assert fast.is_valid and fast.within(REGIONS[name].buffer(1e-6))
    after = problem.footprint_vertices(camera)  # remembered from the polygon's call
    problem._last_footprint = None
    first = problem.footprint_vertices(camera)  # computed afresh, no polygon asked for yet
    assert first == after
    if fast.is_empty:
        assert first == []
    else:
        assert problem.footprint(camera).equals(fast)
        assert Polygon(first).symmetric_difference(reference).area <= 1e-9 * max(reference.area, 1.0)
    first.append((0.0, 0.0))  # a caller's list is its own: the remembered ring is unchanged
    assert problem.footprint_vertices(camera) == after


def test_only_a_convex_region_without_holes_takes_the_fast_path() -> None:
    assert PROBLEMS["box"]._region_halfplanes is not None
    assert PROBLEMS["quadrilateral"]._region_halfplanes is not None
    assert PROBLEMS["non-convex"]._region_halfplanes is None
    holed = Polygon([(-50, -50), (50, -50), (50, 50), (-50, 50)], [[(-5, -5), (5, -5), (5, 5), (-5, 5)]])
    assert CoverageProblem(holed, DENSITY, 1000.0)._region_halfplanes is None
