"""`ptzcov eval`: the JSON of docs/api.md for every shipped scenario and a user file; errors exit non-zero."""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner

from companion.cli import main
from companion.coverage import Scenario, shipped_scenarios

VARIABLES = ["x", "y", "z", "yaw", "pan", "tilt", "focal"]


@pytest.mark.parametrize("name", shipped_scenarios())
def test_eval_json_for_every_shipped_scenario(name: str) -> None:
    result = CliRunner().invoke(main, ["eval", name, "--json"])
    assert result.exit_code == 0, result.output
    out = json.loads(result.output)
    assert set(out) == {"cost", "coverage", "drones"}
    assert math.isfinite(out["cost"]) and out["cost"] > 0
    assert 0 <= out["coverage"]["area"] <= 1 and 0 < out["coverage"]["weighted"] <= 1
    sc = Scenario.load(name)
    assert [d["id"] for d in out["drones"]] == [d.id for d in sc.drones]
    for drone in out["drones"]:
        assert list(drone["gradient"]) == VARIABLES
        assert len(drone["footprint"]) >= 3


def test_eval_of_a_user_file_from_another_directory(tmp_path: Path) -> None:
    source = Path(Scenario.load("paper-case-1").source)
    user = tmp_path / "mine.toml"
    shutil.copy(source, user)
    exe = Path(sys.executable).parent / "ptzcov"
    command = [str(exe)] if exe.exists() else [sys.executable, "-m", "companion.cli"]
    proc = subprocess.run([*command, "eval", str(user), "--json"], capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["coverage"]["area"] == pytest.approx(Scenario.load(user).evaluate().coverage["area"])


def test_eval_human_output_and_errors(tmp_path: Path) -> None:
    runner = CliRunner()
    ok = runner.invoke(main, ["eval", "paper-case-2"])
    assert ok.exit_code == 0 and "area coverage" in ok.output
    bad = tmp_path / "bad.toml"
    bad.write_text("name = 1\n")
    result = runner.invoke(main, ["eval", str(bad)])
    assert result.exit_code != 0
    assert str(bad) in result.output and "name" in result.output
