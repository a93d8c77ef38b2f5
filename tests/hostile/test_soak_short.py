"""The soak benchmark, shortened for CI: 4 drones, 30 simulated s at --speed 1 (~40 s wall; at --speed 2 a loaded 2-core machine overruns). The same three
conditions as ``bench/soak/run.py``: memory growth < 10 % per process, overruns < 1 %, no gap > 0.5 s."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.alone  # its overrun and gap limits are about this process's own load
@pytest.mark.timeout(300)
def test_short_soak_meets_the_three_conditions(tmp_path: Path) -> None:
    res = subprocess.run([sys.executable, str(ROOT / "bench" / "soak" / "run.py"), "--drones", "4",
                          "--duration-s", "30", "--speed", "1", "--sample-s", "1", "--json", "--out", str(tmp_path)],
                         capture_output=True, text=True, timeout=280, cwd=ROOT)
    data = json.loads(res.stdout)
    assert len(data["memory_growth"]["per_process"]) >= 6, data  # 4 companions + vehicle model + router
    assert data["memory_growth"]["max"] < 0.10, data["memory_growth"]
    assert len(data["overrun_ratio"]["per_drone"]) == 4 and data["overrun_ratio"]["max"] < 0.01, data["overrun_ratio"]
    assert data["max_setpoint_gap_s"]["max"] <= 0.5, data["max_setpoint_gap_s"]
    assert data["violations"] == [], data["violations"]
    assert res.returncode == 0, res.stderr[-2000:]
