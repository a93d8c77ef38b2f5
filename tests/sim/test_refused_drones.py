"""How the full simulation handles drones whose companion refused its vehicle at start-up (issue 18), without
processes: the per-drone ``--sitl-param``, reading the reason, waiting for the others, the table, the CLI's
exit status. The whole path with real processes is ``tests/e2e/test_refused.py``."""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pytest
from click.testing import CliRunner
from rich.console import Console

from companion.coverage.errors import InputError
from companion.record.format import RecordWriter
from companion.sim import swarm as swarm_module
from companion.sim.procs import ProcessError
from companion.sim.progress import refused_table, render
from companion.sim.swarm import COMPANION_EXIT_REFUSED, DroneLive, Swarm, SwarmOptions, SwarmRefused
from companion.sim_cli import EXIT_NO_DRONE_FLEW, sim_command

REASON = "COM_OBL_RC_ACT = 7: on offboard loss the vehicle will Disarm"


def _swarm(tmp_path: Path, *params: str, scenario: str = "paper-case-2") -> Swarm:
    return Swarm(SwarmOptions(scenario=scenario, run_dir=tmp_path / "run", sitl_params=params))


def test_a_drone_parameter_goes_to_that_drones_vehicle_instance(tmp_path: Path) -> None:
    s = _swarm(tmp_path, "MPC_TKO_SPEED=3", "2:COM_OBL_RC_ACT=7", "3:GF_ACTION=4")
    assert s.ranks == {1: 0, 2: 1, 3: 2}
    assert s.sitl_params == ["MPC_TKO_SPEED=3", "1:COM_OBL_RC_ACT=7", "2:GF_ACTION=4"]


@pytest.mark.parametrize("bad", ["9:COM_OBL_RC_ACT=7", "x:COM_OBL_RC_ACT=7"])
def test_a_parameter_for_no_drone_is_refused_before_anything_starts(tmp_path: Path, bad: str) -> None:
    with pytest.raises(InputError, match=r"--sitl-param.*no drone"):
        _swarm(tmp_path, bad)
    assert not (tmp_path / "run").exists()


class _Child:
    """A companion child that already exited with ``code``."""

    def __init__(self, name: str, code: int, log: str = "") -> None:
        self.name, self.log = name, log
        self.proc = SimpleNamespace(poll=lambda: code)

    def alive(self) -> bool:
        return False

    def tail(self, n: int = 600) -> str:
        return self.log[-n:]


class _Live(_Child):
    def __init__(self, name: str) -> None:
        super().__init__(name, 0)

    def alive(self) -> bool:
        return True


class _Operator:
    def __init__(self, alive: set[int]) -> None:
        self.alive = alive

    def alive_ids(self, timeout_s: float) -> set[int]:
        return self.alive


def test_a_refused_companion_is_marked_with_the_reason_from_its_record_and_the_others_are_awaited(
        tmp_path: Path) -> None:
    s = _swarm(tmp_path)
    record = RecordWriter(s.o.run_dir / "records" / "drone-2.jsonl")
    record.write("event", t=0.0, event="refused", detail=REASON, refused=[])
    record.close()
    refused = _Child("companion-2", COMPANION_EXIT_REFUSED)
    s.children = [_Live("sitl_mock"), _Live("companion-1"), refused, _Live("companion-3")]  # type: ignore[list-item]
    for i in (1, 3):
        s.drones[i].mode = "idle"
    s._wait_alive(_Operator({1, 3}))
    assert s.drones[2].mode == "refused" and s.drones[2].reason == REASON
    assert refused not in s.children and s.flying_ids() == {1, 3}


def test_without_a_record_the_reason_is_the_logs_last_line(tmp_path: Path) -> None:
    s = _swarm(tmp_path, scenario="paper-case-1")
    s.children = [_Child("companion-1", COMPANION_EXIT_REFUSED, "start\nrefused to fly: GF_ACTION = 4\n"),  # type: ignore[list-item]
                  _Child("companion-2", COMPANION_EXIT_REFUSED)]  # type: ignore[list-item]
    s._wait_alive(_Operator(set()))  # returns at once: no drone is left to wait for
    assert s.drones[1].reason == "refused to fly: GF_ACTION = 4"
    assert s.drones[2].reason == f"exit status {COMPANION_EXIT_REFUSED}"
    assert s.flying_ids() == set()
    with pytest.raises(SwarmRefused, match=r"no drone could fly: drone 1 refused \(refused to fly: GF_ACTION"):
        raise SwarmRefused(s.drones)


def test_any_other_exit_during_start_up_fails_the_run(tmp_path: Path) -> None:
    s = _swarm(tmp_path)
    s.children = [_Child("companion-1", 1, "Traceback ...")]  # type: ignore[list-item]
    with pytest.raises(ProcessError, match="companion-1 exited with 1 during start-up"):
        s._wait_alive(_Operator(set()))
    s = _swarm(tmp_path)
    # exit 3 means refused only for a companion
    s.children = [_Child("mesh.router", COMPANION_EXIT_REFUSED)]  # type: ignore[list-item]
    with pytest.raises(ProcessError, match=r"mesh\.router exited with 3"):
        s._wait_alive(_Operator(set()))


def test_a_stop_during_start_up_says_so(tmp_path: Path) -> None:
    s = _swarm(tmp_path)
    s.request_stop()
    with pytest.raises(ProcessError, match="stopped during start-up"):
        s._wait_alive(_Operator(set()))


def _text(renderable: Any) -> str:
    console = Console(record=True, width=200)
    console.print(renderable)
    return console.export_text()


def test_the_live_table_shows_each_refused_drone_and_why() -> None:
    drones = {1: DroneLive(1, "coverage", {"mavlink_age_s": 0.1, "setpoint_gap_s": 0.1, "tick_rate_hz": 10.0}),
              2: DroneLive(2, "refused", reason=REASON)}
    import numpy as np

    result = SimpleNamespace(pair_horizontal_m=[np.array([])], violations={},
                             states=[np.array([[1.0, 2.0, 30.0, 0.0, 0.0, 0.0, 8.0]])])
    monitor = SimpleNamespace(result=result, scenario=SimpleNamespace(objective=SimpleNamespace(target_coverage=0.9)),
                              ids=(1,))  # the monitor watches the flying drone only
    text = _text(render("paper-case-1", 3.0, 0.25, drones, monitor))
    assert "target 90%" in text and "drone 2 refused to fly: COM_OBL_RC_ACT = 7" in text
    row1 = next(line for line in text.splitlines() if line.strip().startswith("1 "))
    assert "30.0" in row1 and "coverage" in row1
    row2 = next(line for line in text.splitlines() if line.strip().startswith("2 "))
    assert "refused" in row2 and "30.0" not in row2  # no state of the flying drone in its row
    text = _text(render("x", 0.0, 0.0, drones, SimpleNamespace(
        result=SimpleNamespace(pair_horizontal_m=[], violations={}, states=[]),
        scenario=SimpleNamespace(objective=SimpleNamespace(target_coverage=None)), ids=(1,))))
    assert "target" not in text
    table = _text(refused_table({2: DroneLive(2, "refused", reason=REASON), 3: DroneLive(3, "refused")}))
    assert "no drone could fly" in table and REASON in table


def test_sim_exits_3_with_every_drone_refused_in_the_table_and_the_summary(tmp_path: Path,
                                                                           monkeypatch: pytest.MonkeyPatch) -> None:
    class Refusing(Swarm):
        def run(self) -> Any:
            for d in self.drones.values():
                d.mode, d.reason = "refused", REASON
            raise SwarmRefused(self.drones)

    monkeypatch.setattr(swarm_module, "Swarm", Refusing)
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    result = CliRunner().invoke(sim_command, ["paper-case-1", "--json", "--run-dir", str(run_dir)])
    assert result.exit_code == EXIT_NO_DRONE_FLEW == 3, result.output
    data = json.loads(result.stdout)
    assert [(d["id"], d["state"], d["reason"]) for d in data["drones"]] == [(1, "refused", REASON),
                                                                           (2, "refused", REASON)]
    assert json.loads((run_dir / "summary.json").read_text()) == data
    assert "no drone could fly" in result.stderr and REASON in result.stderr
    without_json = CliRunner().invoke(sim_command, ["paper-case-1", "--run-dir", str(run_dir)])
    assert without_json.exit_code == 3 and without_json.stdout == ""  # the summary goes to summary.json only


def test_sim_that_fails_otherwise_exits_1_naming_the_failure(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    class Failing(Swarm):
        def run(self) -> Any:
            raise ProcessError("companion-1 died (exit 1): Traceback")

    monkeypatch.setattr(swarm_module, "Swarm", Failing)
    result = CliRunner().invoke(sim_command, ["paper-case-1", "--json", "--run-dir", str(tmp_path / "run")])
    assert result.exit_code == 1 and result.stdout == ""
    assert "ptzcov sim failed: companion-1 died" in result.stderr
