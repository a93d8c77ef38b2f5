"""The companion process with a MAVLink signing key and an autopilot that cannot sign (issue 21 item 4): it
exits at start-up with its own status, one log line naming the stack and the release, and a ``refused``
event in its flight record, and never commands the vehicle. No mesh router is needed: it never gets there."""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest

from companion.node.app import EXIT_SIGNING_REFUSED
from companion.sim.configs import to_toml
from companion.sim.procs import python_argv
from tests.harness import REPO, ChildProcess, start_vehicle_model
from tests.node.helpers import good_config


@pytest.mark.timeout(90)
def test_px4_without_signing_exits_at_start_up_naming_it(tmp_path: Path) -> None:
    key = tmp_path / "mavlink.key"
    key.write_text(bytes(range(1, 33)).hex() + "\n")
    key.chmod(0o600)
    with start_vehicle_model("px4", extra=["--signing-key", str(key)], log_path=tmp_path / "sitl.log") as sitl:
        record = tmp_path / "rec.jsonl"
        doc = good_config(drone={"id": 1}, vehicle={"connection": sitl.connection(), "signing_key": str(key)},
                          record={"path": str(record)})  # connect_timeout_s stays 30 s: the diagnosis is sooner
        cfg = tmp_path / "drone.toml"
        cfg.write_text(to_toml(doc))
        t0 = time.monotonic()
        comp = ChildProcess(python_argv("-m", "companion.cli", "companion", "--config", str(cfg)), "companion",
                            tmp_path / "companion.log")
        code = comp.wait_exit(45.0)
        assert code == EXIT_SIGNING_REFUSED == 4, comp.tail()
        assert time.monotonic() - t0 < 25.0  # start-up and a few seconds of diagnosis, not the 30 s wait
        log = comp.tail(100_000)
        assert ("refused to fly: signing is configured but the autopilot (PX4 1.15.0, sysid 1) sends unsigned "
                "MAVLink: PX4 before v1.17 has no MAVLink signing") in log, log
        with sitl.control() as cc:
            truth = cc.truth(0)
            assert not truth["armed"] and truth["mode"] == "AUTO.LOITER"
    events = [r for r in map(json.loads, record.read_text().splitlines()) if r.get("type") == "event"]
    [refused] = [e for e in events if e["event"] == "refused"]
    assert refused["autopilot"] == "PX4" and refused["version"] == "1.15.0" and "unsigned" in refused["detail"]


def test_the_unit_does_not_restart_on_a_refusal() -> None:
    """systemd: a refused start-up (bad configuration 2, failsafe parameters 3, signing 4) is not retried."""
    unit = (REPO / "deploy" / "ptzcov-companion.service").read_text()
    [line] = [ln for ln in unit.splitlines() if ln.startswith("RestartPreventExitStatus=")]
    assert set(line.split("=", 1)[1].split()) >= {"2", "3", "4"}
