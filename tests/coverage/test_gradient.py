"""Theorem 1 (corrected) against central finite differences of J, over random configurations."""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from shapely.geometry import Polygon, box

from companion.coverage import Camera, CameraSpec, CameraState, CoverageProblem, PolygonDensity
from companion.coverage.density import WeightedPolygon

from .conftest import PAPER_DENSITY, finite_difference_gradient

STEPS = np.array([1e-2, 1e-2, 1e-2, 1e-4, 1e-4, 1e-4, 1e-3])
SQUARE = box(-60, -60, 60, 60)
L_SHAPE = Polygon([(-60, -60), (60, -60), (60, 0), (0, 0), (0, 60), (-60, 60)])
PROBLEMS = {
    "square": CoverageProblem(SQUARE, PAPER_DENSITY, 1000.0),
    "l-shape": CoverageProblem(L_SHAPE, PAPER_DENSITY, 1000.0),
    "polygons": CoverageProblem(
        SQUARE,
        PolygonDensity([WeightedPolygon(box(-30, -10, 20, 40), 1.0), WeightedPolygon(box(0, 0, 50, 20), 2.0)]),
        50.0,
    ),
}

camera_states = st.builds(
    CameraState,
    x=st.floats(-45, 45),
    y=st.floats(-45, 45),
    z=st.floats(15, 80),
    yaw_rad=st.floats(-np.pi, np.pi),
    pan_rad=st.floats(-1.35, 1.35),  # past ~1.27 rad a corner ray misses the ground: unbounded footprint
    tilt_rad=st.floats(-1.35, 1.35),
    focal_mm=st.floats(3.0, 30.0),
)


def assert_matches_finite_differences(problem: CoverageProblem, cameras: dict[int, Camera]) -> None:
    """Every drone's gradient against central differences at ``STEPS``; a variable that misses there is
    tried again at a tenth of the step. J has kinks (a footprint vertex crossing a density edge or
    another footprint's edge): one within a step of the point spoils that difference, not the gradient,
    and a smaller step leaves it outside (a hypothesis-found case: a kink 3–10 mm from a drone)."""
    cost, terms = problem.cost_and_gradients(cameras)
    analytic = np.array([terms[k].gradient for k in cameras])
    scale = np.abs(analytic).max(axis=0)
    ok = np.zeros(7, dtype=bool)
    for steps in (STEPS, STEPS / 10):
        numeric = np.array([finite_difference_gradient(problem, cameras, k, steps) for k in cameras])
        floor = 200 * np.finfo(float).eps * abs(cost) / steps  # FD round-off floor: a few ulps of J over the step
        error = np.abs(analytic - numeric).max(axis=0)
        ok |= error <= 1e-5 * scale + floor
        if ok.all():
            return
    assert ok.all(), (error, scale, floor)


@settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(states=st.lists(camera_states, min_size=1, max_size=6), problem=st.sampled_from(sorted(PROBLEMS)))
def test_gradient_matches_finite_differences(states: list[CameraState], problem: str) -> None:
    # coincident cameras share their edges: J has a kink there, no gradient to check; so do two cameras with
    # the same height, attitude and focal length side by side (their footprints' edges lie on one line)
    for i, a in enumerate(states):
        for b in states[i + 1 :]:
            assume(abs(a.x - b.x) + abs(a.y - b.y) > 1.0)
            assume((a.z, a.yaw_rad, a.pan_rad, a.tilt_rad, a.focal_mm) != (b.z, b.yaw_rad, b.pan_rad, b.tilt_rad, b.focal_mm))
    cameras = {k + 1: Camera(CameraSpec(), s) for k, s in enumerate(states)}
    assert_matches_finite_differences(PROBLEMS[problem], cameras)


def test_gradient_of_overlapping_zoomed_and_tilted_cameras() -> None:
    states = [
        CameraState(-10, -5, 40, 0.3, 0.1, -0.2, 8),
        CameraState(5, 3, 45, 1.0, -0.2, 0.3, 9),
        CameraState(0, 15, 50, -0.5, 0.4, 0.1, 7),
        CameraState(30, 40, 30, 2.0, 1.3, -0.1, 25),  # near the horizon, partly outside Q
    ]
    cameras = {k + 1: Camera(CameraSpec(), s) for k, s in enumerate(states)}
    assert_matches_finite_differences(PROBLEMS["square"], cameras)


def test_gradient_uses_only_overlapping_neighbours(paper_problem: CoverageProblem) -> None:
    own = Camera(CameraSpec(), CameraState(0, 0, 40))
    overlapping = Camera(CameraSpec(), CameraState(10, 5, 40))
    far = Camera(CameraSpec(), CameraState(150, 150, 40))
    with_far = paper_problem.drone_terms(own, [overlapping, far]).gradient
    without_far = paper_problem.drone_terms(own, [overlapping]).gradient
    alone = paper_problem.drone_terms(own).gradient
    np.testing.assert_array_equal(with_far, without_far)
    assert not np.allclose(alone, without_far)  # the overlap changes the gradient


def test_camera_looking_above_the_horizon_sees_nothing(paper_problem: CoverageProblem) -> None:
    cam = Camera(CameraSpec(), CameraState(0, 0, 40, 0.0, 1.9, 0.0, 8))
    terms = paper_problem.drone_terms(cam)
    assert paper_problem.footprint(cam).is_empty
    np.testing.assert_array_equal(terms.gradient, np.zeros(7))
    assert paper_problem.cost({1: cam}) == paper_problem.baseline * paper_problem.density_mass
