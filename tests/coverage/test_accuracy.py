"""J and the coverage rates against values computed independently (closed forms, refined quadrature)."""

from __future__ import annotations

import math

import pytest
from shapely.geometry import box

from companion.coverage import (
    Camera,
    CameraSpec,
    CameraState,
    CoverageProblem,
    GaussianMixture,
    GaussianTerm,
    QuadratureSettings,
)
from companion.coverage.coverage_rate import area_coverage

from .conftest import PAPER_DENSITY

ONE_TERM = GaussianMixture((GaussianTerm(1.0, (20.0, 40.0), (20.0, 40.0)),))


def gaussian_box_integral(term: GaussianTerm, x0: float, x1: float, y0: float, y1: float) -> float:
    (cx, cy), (sx, sy) = term.center, term.scale
    ix = sx * math.sqrt(math.pi) / 2 * (math.erf((x1 - cx) / sx) - math.erf((x0 - cx) / sx))
    iy = sy * math.sqrt(math.pi) / 2 * (math.erf((y1 - cy) / sy) - math.erf((y0 - cy) / sy))
    return term.weight * ix * iy


def test_density_mass_and_uncovered_cost_are_exact() -> None:
    problem = CoverageProblem(box(-200, -200, 200, 200), ONE_TERM, 1000.0)
    exact = gaussian_box_integral(ONE_TERM.terms[0], -200, 200, -200, 200)
    assert problem.density_mass == pytest.approx(exact, rel=1e-12)
    assert problem.cost({}) == pytest.approx(1000.0 * exact, rel=1e-12)


def test_weighted_coverage_of_a_nadir_footprint_is_exact() -> None:
    problem = CoverageProblem(box(-200, -200, 200, 200), ONE_TERM, 1000.0)
    cam = Camera(CameraSpec(), CameraState(10.0, 30.0, 40.0, focal_mm=8.0))  # 25 m × 15 m footprint
    covered = problem.drone_terms(cam).covered_mass
    exact = gaussian_box_integral(ONE_TERM.terms[0], 10 - 12.5, 10 + 12.5, 30 - 7.5, 30 + 7.5)
    assert covered == pytest.approx(exact, rel=1e-10)


@pytest.mark.parametrize("tilted", [False, True])
def test_cost_matches_a_much_finer_quadrature(tilted: bool) -> None:
    states = [
        CameraState(-10, -5, 40, 0.3, 0.1 if not tilted else 1.1, -0.2, 8),
        CameraState(5, 3, 45, 1.0, -0.2, 0.3, 9),
        CameraState(0, 15, 50, -0.5, 0.4, 0.1 if not tilted else -1.0, 7),
    ]
    cameras = {k: Camera(CameraSpec(), s) for k, s in enumerate(states)}
    region = box(-200, -200, 200, 200)
    default = CoverageProblem(region, PAPER_DENSITY, 1000.0).cost(cameras)
    reference = CoverageProblem(region, PAPER_DENSITY, 1000.0, QuadratureSettings(12, 16, 0.1, 0.1)).cost(cameras)
    assert default == pytest.approx(reference, rel=1e-8)
    covered_default = 1000.0 * CoverageProblem(region, PAPER_DENSITY, 1000.0).density_mass - default
    covered_reference = 1000.0 * CoverageProblem(region, PAPER_DENSITY, 1000.0).density_mass - reference
    assert covered_default == pytest.approx(covered_reference, rel=1e-7)  # the part that depends on χ


def test_area_of_interest_of_one_gaussian_is_its_ellipse() -> None:
    aoi = ONE_TERM.area_of_interest(box(-200, -200, 200, 200), math.exp(-1))
    assert aoi.area == pytest.approx(math.pi * 20 * 40, rel=1e-4)


def test_area_coverage_of_half_the_ellipse() -> None:
    region = box(-200, -200, 200, 200)
    aoi = ONE_TERM.area_of_interest(region, math.exp(-1))
    east_half = box(20, -200, 200, 200)
    assert area_coverage(aoi, [east_half]) == pytest.approx(0.5, abs=1e-4)
    assert area_coverage(aoi, [region]) == pytest.approx(1.0, abs=1e-12)
    assert area_coverage(aoi, []) == 0.0
