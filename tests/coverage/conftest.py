from __future__ import annotations

import numpy as np
import pytest
from shapely.geometry import box

from companion.coverage import Camera, CameraState, CoverageProblem, GaussianMixture, GaussianTerm

PAPER_DENSITY = GaussianMixture(
    (GaussianTerm(1.0, (0.0, 20.0), (20.0, 40.0)), GaussianTerm(1.0, (50.0, 50.0), (50.0, 20.0)))
)


@pytest.fixture(scope="session")
def paper_problem() -> CoverageProblem:
    return CoverageProblem(box(-200, -200, 200, 200), PAPER_DENSITY, 1000.0)


def finite_difference_gradient(
    problem: CoverageProblem, cameras: dict[int, Camera], drone_id: int, steps: np.ndarray
) -> np.ndarray:
    """Central differences of J with one Richardson step (O(h⁴))."""
    base = cameras[drone_id].state.as_vector()
    grad = np.zeros(7)

    def cost_at(vec: np.ndarray) -> float:
        moved = dict(cameras)
        moved[drone_id] = Camera(cameras[drone_id].spec, CameraState.from_vector(vec))
        return problem.cost(moved)

    for v in range(7):
        estimates = []
        for h in (steps[v], steps[v] / 2):
            plus, minus = base.copy(), base.copy()
            plus[v] += h
            minus[v] -= h
            estimates.append((cost_at(plus) - cost_at(minus)) / (2 * h))
        grad[v] = (4 * estimates[1] - estimates[0]) / 3
    return grad
