"""``CoverageProblem.covered_mass``: ∫ φ over the union of the footprints, without cells or gradients, equals
the sum of every drone's ``covered_mass`` (what ``ptzcov sim``'s monitor used to compute with every gradient)."""

from __future__ import annotations

import dataclasses
import random

import numpy as np
import pytest
from shapely.geometry import box

from companion.coverage.density import DensityMap, PolygonDensity, RasterDensity, WeightedPolygon
from companion.coverage.scenario import Scenario

SCENARIOS = ["paper-case-1", "paper-case-2", "paper-case-3", "paper-case-4", "gsd-case-1", "keep-inside"]


@pytest.mark.parametrize("name", SCENARIOS)
def test_covered_mass_of_the_union_is_the_sum_of_the_drones_shares(name: str) -> None:
    sc = Scenario.load(name)
    problem = sc.problem
    rng = random.Random(name)
    for trial in range(6):
        states = {}
        for d in sc.drones:
            s = d.initial
            if trial:  # the initial states, then moved about: overlaps, footprints leaving Q, none at all
                s = dataclasses.replace(
                    s, x=s.x + rng.uniform(-40, 40), y=s.y + rng.uniform(-40, 40),
                    z=max(3.0, s.z + rng.uniform(-8, 8)),
                    yaw_rad=s.yaw_rad + rng.uniform(-0.5, 0.5), pan_rad=rng.uniform(-0.4, 0.4),
                    tilt_rad=rng.uniform(-0.4, 0.4))
            states[d.id] = s
        cams = sc.cameras(states)
        _, terms = problem.cost_and_gradients(cams)
        want = sum(t.covered_mass for t in terms.values())
        got = problem.covered_mass([problem.footprint(c) for c in cams.values()])
        assert got == pytest.approx(want, rel=1e-9, abs=1e-12 * problem.density_mass), (name, trial)


def test_nothing_covered_is_zero() -> None:
    problem = Scenario.load("paper-case-1").problem
    assert problem.covered_mass([]) == 0.0


@pytest.mark.parametrize("density", [
    PolygonDensity([WeightedPolygon(box(-30, -10, 20, 40), 1.0), WeightedPolygon(box(0, 0, 50, 20), 2.0)]),
    RasterDensity(np.arange(144, dtype=float).reshape(12, 12) % 5, (-60, -60, 60, 60)),
], ids=["polygons", "raster"])
def test_piecewise_densities_too(density: DensityMap) -> None:
    """Many density pieces, each with its own value: the union is cut piece by piece."""
    sc = Scenario.load("paper-case-3").with_density(density)
    problem = sc.problem
    rng = random.Random(7)
    for _ in range(5):
        states = {d.id: dataclasses.replace(d.initial, x=rng.uniform(-50, 50), y=rng.uniform(-50, 50),
                                            z=rng.uniform(10, 40)) for d in sc.drones}
        cams = sc.cameras(states)
        _, terms = problem.cost_and_gradients(cams)
        want = sum(t.covered_mass for t in terms.values())
        got = problem.covered_mass([problem.footprint(c) for c in cams.values()])
        assert got == pytest.approx(want, rel=1e-9, abs=1e-12 * problem.density_mass)
