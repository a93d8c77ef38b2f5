"""The paper's Section 4, reproduced by the kinematic simulation (regression tests)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from companion.coverage import Scenario
from companion.sim.kinematic import SimResult, SimSettings, run_kinematic

#: Case 4's start as proposed to the lead (a row south of the density, 32 m apart): from here the drones
#: converge on the density, so without avoidance they come closer than r (the paper's Fig. 14/16).
CASE_4_START = [(-48.0, -40.0, 40.0), (-16.0, -40.0, 45.0), (16.0, -40.0, 50.0), (48.0, -40.0, 55.0)]


def _case_4(name: str) -> Scenario:
    sc = Scenario.load(name)
    drones = tuple(
        dataclasses.replace(d, initial=dataclasses.replace(d.initial, x=x, y=y, z=z))
        for d, (x, y, z) in zip(sc.drones, CASE_4_START, strict=True)
    )
    return dataclasses.replace(sc, drones=drones)


def _run(sc: Scenario, duration_s: float = 120.0, stop: bool = True) -> SimResult:
    return run_kinematic(sc, SimSettings(duration_s=duration_s, stop_at_target=stop))


def test_case_1_reaches_95_percent() -> None:
    r = _run(Scenario.load("paper-case-1"))
    assert r.reached_target and r.area_coverage[-1] >= 0.95
    assert r.sim_time_s < 120.0 and not r.violations


def test_case_2_reaches_93_percent_with_drone_1_yaw_at_90_degrees() -> None:
    r = _run(Scenario.load("paper-case-2"))
    assert r.reached_target and r.area_coverage[-1] >= 0.93
    final = r.final_states()
    assert math.degrees(final[1].yaw_rad) == pytest.approx(90.0, abs=1.0)
    assert not r.violations


def test_case_3_reaches_97_percent_at_35_m_by_zooming() -> None:
    r = _run(Scenario.load("paper-case-3"))
    assert r.reached_target and r.area_coverage[-1] >= 0.97
    heights = np.array([s[:, 2] for s in r.states])
    assert np.all(heights == 35.0)  # z is not free: held exactly
    focal = r.states[-1][:, 6]
    assert np.all(np.abs(focal - 8.0) > 1.0)  # every camera zoomed out
    assert not r.violations


def test_case_4_avoidance_keeps_horizontal_separation_above_r() -> None:
    r = _run(_case_4("paper-case-4"))
    assert r.reached_target and r.area_coverage[-1] >= 0.85
    horizontal, _ = r.min_separation_m()
    assert horizontal > 30.0
    assert all(np.all(h > 30.0) for h in r.pair_horizontal_m)  # at every step
    assert not r.violations


def test_case_4_without_avoidance_falls_below_r() -> None:
    r = _run(_case_4("paper-case-4-no-avoidance"))
    assert r.reached_target
    horizontal, _ = r.min_separation_m()
    assert horizontal < 30.0
