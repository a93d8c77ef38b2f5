"""Beyond the paper: a GSD requirement stops the climb; footprints can be kept inside Q."""

from __future__ import annotations

import numpy as np

from companion.coverage import Scenario
from companion.coverage.outside import outside_area_m2
from companion.sim.kinematic import SimSettings, run_kinematic


def test_gsd_objective_stops_the_climb_while_the_paper_y_keeps_climbing() -> None:
    settings = SimSettings(duration_s=45.0, stop_at_target=False, rate_hz=5.0)
    gsd = run_kinematic(Scenario.load("gsd-case-1"), settings)
    paper = run_kinematic(Scenario.load("paper-case-1"), settings)
    z_gsd = np.array([s[:, 2] for s in gsd.states])
    z_paper = np.array([s[:, 2] for s in paper.states])
    # the paper's Y: still climbing at full rate late in the run (or at the ceiling)
    assert np.all(z_paper[-1] > 100.0)
    # the GSD objective: levelled off well below, with a useful coverage
    late = z_gsd[int(0.8 * len(z_gsd)) :]
    assert np.all(late.max(axis=0) - late.min(axis=0) < 1.0)
    assert np.all(z_gsd[-1] < 90.0)
    assert gsd.area_coverage[-1] > 0.6


def test_keep_inside_pulls_footprints_back_into_q() -> None:
    settings = SimSettings(duration_s=30.0, rate_hz=5.0)
    results = {name: run_kinematic(Scenario.load(name), settings) for name in ("keep-inside", "keep-inside-off")}
    outside = {}
    for name, r in results.items():
        sc = r.scenario
        outside[name] = sum(outside_area_m2(sc.drone(i).camera, s, sc.region) for i, s in r.final_states().items())
    assert outside["keep-inside-off"] > 100.0
    assert outside["keep-inside"] < 0.2 * outside["keep-inside-off"]
    assert results["keep-inside"].area_coverage[-1] > 0.8
