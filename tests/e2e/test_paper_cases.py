"""The paper's four cases end to end: vehicle models, Zenoh router, one companion process per drone, the
operator — over MAVLink and Zenoh on loopback (``ptzcov sim``, no --kinematic)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from tests.e2e.conftest import run_sim


def _common(data: dict, target: float) -> None:
    assert data["mode"] == "full"
    assert data["reached_target"], data["final_coverage"]
    assert data["final_coverage"]["area"] >= target
    assert data["violations"] == []
    for d in data["drones"]:
        assert 0.0 < d["max_setpoint_gap_s"] <= 0.5, d
        assert d["tick_rate_hz"] > 5.0, d  # the companions ran their control loops


@pytest.mark.timeout(200)
def test_case_1_reaches_95_percent(tmp_path: Path) -> None:
    data = run_sim("paper-case-1", tmp_path / "run")
    _common(data, 0.95)
    # the flight records are plottable (ptzcov plot RUN)
    from companion.record.plot_cli import figures_from_run

    paths = figures_from_run(tmp_path / "run", tmp_path / "fig")
    assert paths and all(p.stat().st_size > 1000 for p in paths)


@pytest.mark.timeout(200)
def test_case_2_reaches_93_percent_with_drone_1_yaw_at_90(tmp_path: Path) -> None:
    # 93 % comes after ~30 simulated s and 100 % after ~40 (drones climbing at 5 m/s): 45 s holds it
    data = run_sim("paper-case-2", tmp_path / "run", "--no-stop", duration_s=45.0)
    _common(data, 0.93)
    d1 = next(d for d in data["drones"] if d["id"] == 1)
    assert abs(d1["final"]["yaw_deg"] - 90.0) < 3.0, d1


@pytest.mark.timeout(200)
def test_case_3_reaches_97_percent_at_35_m_with_zoom(tmp_path: Path) -> None:
    data = run_sim("paper-case-3", tmp_path / "run")
    _common(data, 0.97)
    finals = [d["final"] for d in data["drones"]]
    assert all(abs(f["z"] - 35.0) < 1.0 for f in finals), finals
    assert any(abs(f["focal_mm"] - 8.0) > 0.5 for f in finals), finals  # the zoom moved


@pytest.mark.timeout(200)
def test_case_4_reaches_85_percent_keeping_30_m_apart(tmp_path: Path) -> None:
    data = run_sim("paper-case-4", tmp_path / "run")
    _common(data, 0.85)
    assert data["min_separation_m"]["horizontal"] > 30.0


@pytest.mark.timeout(200)
def test_case_1_with_ardupilot(tmp_path: Path) -> None:
    data = run_sim("paper-case-1", tmp_path / "run", "--autopilot", "ardupilot")
    _common(data, 0.95)


@pytest.mark.timeout(220)
def test_operator_changes_the_map_mid_run(tmp_path: Path) -> None:
    new_map = tmp_path / "new-map.json"
    new_map.write_text(json.dumps({"gaussian": [{"weight": 1.0, "center": [-40.0, -30.0], "scale": [20.0, 40.0]}]}))
    # case 1 with an 85 % target: on the mirrored map the last few per cent take another 80 s (the target
    # itself is case 1's test; this one is about the change)
    import companion.scenarios

    scenario = tmp_path / "case-1-to-85.toml"
    text = (Path(companion.scenarios.__file__).with_name("paper-case-1.toml")).read_text(encoding="utf-8")
    assert "target_coverage = 0.95" in text
    scenario.write_text(text.replace("target_coverage = 0.95", "target_coverage = 0.85"), encoding="utf-8")
    data = run_sim(str(scenario), tmp_path / "run", "--change-density", str(new_map), "--change-at", "5",
                   duration_s=180.0, timeout_s=210.0)
    assert "density_changed_at_s" in data
    _common(data, 0.85)
    # coverage was measured on the new AOI: it dropped after the change, then rose to the target
    rows = [r for r in data["coverage_over_time"] if r[0] >= data["density_changed_at_s"]]
    assert min(r[1] for r in rows) < 0.5 <= 0.85 <= rows[-1][1]
    assert all(math.isfinite(r[1]) for r in rows)
