"""``ptzcov sim`` with vehicles whose failsafe parameters the start-up check refuses (issue 18): the real
vehicle model holds the value, each companion reads it over MAVLink and refuses, and the sim shows it."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from companion.record.format import read_records

from .conftest import run_sim_process


@pytest.mark.timeout(120)
def test_no_drone_flies_when_every_vehicle_disarms_on_offboard_loss(tmp_path: Path) -> None:
    code, out, err = run_sim_process("paper-case-1", tmp_path / "run", "--sitl-param", "COM_OBL_RC_ACT=7",
                                     duration_s=60.0, timeout_s=100.0)
    assert code == 3, err[-2000:]
    data = json.loads(out)
    assert data["reached_target"] is False and data["steps"] == 0
    assert [d["state"] for d in data["drones"]] == ["refused", "refused"]
    for d in data["drones"]:
        assert d["reason"].startswith("COM_OBL_RC_ACT = 7: ") and "Disarm" in d["reason"], d
    assert "no drone could fly" in err and "COM_OBL_RC_ACT = 7" in err
    assert json.loads((tmp_path / "run" / "summary.json").read_text()) == data
    for i in (1, 2):  # the companion refused before taking control: nothing ticked, nothing was commanded
        records = list(read_records(tmp_path / "run" / "records" / f"drone-{i}.jsonl"))
        assert not [r for r in records if r["type"] == "tick"]
        [refused] = [r for r in records if r["type"] == "event" and r["event"] == "refused"]
        assert refused["refused"] == [{"param": "COM_OBL_RC_ACT", "value": 7, "text": refused["refused"][0]["text"]}]


@pytest.mark.slow
@pytest.mark.timeout(150)
def test_one_refused_drone_stays_on_the_ground_and_the_others_cover(tmp_path: Path) -> None:
    code, out, err = run_sim_process("paper-case-2", tmp_path / "run", "--sitl-param", "2:GF_ACTION=4",
                                     duration_s=25.0, timeout_s=130.0)
    assert code == 0, err[-3000:]
    data = json.loads(out)
    drones = {d["id"]: d for d in data["drones"]}
    assert sorted(drones) == [1, 2, 3]
    assert drones[2]["state"] == "refused" and drones[2]["reason"].startswith("GF_ACTION = 4: ")
    assert "final" not in drones[2]
    for i in (1, 3):
        assert drones[i]["state"] == "coverage", drones[i]
        assert drones[i]["final"]["z"] > 5.0  # took off
    assert data["steps"] > 0 and data["final_coverage"]["area"] > 0.0
    assert "drone 2 refused to fly: GF_ACTION = 4" in err
