"""``ptzcov sim``: the kinematic run, the §6 JSON contract on stdout, figures, and the full mode's input check."""

from __future__ import annotations

import json
from pathlib import Path

from click.testing import CliRunner

from companion.sim_cli import sim_command


def test_full_mode_refuses_an_unknown_scenario_before_starting_anything(tmp_path: Path) -> None:
    # the full simulation itself is tested end to end in tests/e2e, on free ports
    result = CliRunner().invoke(sim_command, ["no-such-scenario", "--run-dir", str(tmp_path / "run")])
    assert result.exit_code == 1
    assert "no such file" in result.output
    assert not (tmp_path / "run").exists()


def test_json_summary_is_the_only_stdout_and_follows_design_6(tmp_path: Path) -> None:
    result = CliRunner().invoke(
        sim_command, ["paper-case-3", "--kinematic", "--json", "--plot", str(tmp_path)]
    )
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout)
    assert data["scenario"] == "paper-case-3" and data["reached_target"] is True and data["target"] == 0.97
    assert data["final_coverage"]["area"] >= 0.97
    assert {"horizontal", "3d"} <= set(data["min_separation_m"])
    assert data["steps"] > 0 and data["sim_time_s"] > 0 and data["violations"] == []
    rows = data["coverage_over_time"]
    assert rows[0][0] == 0.0 and all(len(r) == 3 for r in rows)
    assert [d["id"] for d in data["drones"]] == [1, 2, 3, 4]
    final = data["drones"][0]["final"]
    assert set(final) == {"x", "y", "z", "yaw_deg", "pan_deg", "tilt_deg", "focal_mm"} and final["z"] == 35.0
    assert data["drones"][0]["tick_rate_hz"] == 10.0 and data["drones"][0]["max_setpoint_gap_s"] == 0.1
    pngs = sorted(p.name for p in tmp_path.glob("*.png"))
    assert len(pngs) == 5 and all(p.startswith("paper-case-3-") for p in pngs)
    assert all((tmp_path / p).stat().st_size > 10_000 for p in pngs)


def test_unknown_scenario_is_a_clear_error() -> None:
    result = CliRunner().invoke(sim_command, ["no-such-scenario", "--kinematic"])
    assert result.exit_code == 1
    assert "no-such-scenario" in result.output
