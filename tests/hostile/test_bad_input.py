"""Bad input: every malformed density file is refused naming the file and the field, and the running swarm
keeps its current map — also when a map the engine refuses arrives genuinely signed over the mesh; a bad
companion configuration is refused before any MAVLink or Zenoh traffic."""

from __future__ import annotations

import socket
import subprocess
import time
from pathlib import Path
from typing import Any

import pytest
from click.testing import CliRunner

from companion.sim.configs import to_toml
from companion.sim.procs import python_argv
from tests.harness import wait_until
from tests.hostile.bad_maps import BAD_MAPS
from tests.hostile.stack import ORIGIN, REGION, SWARM, Stack
from tests.node.helpers import good_config


def _density_set(stack: Stack, path: Path, state_file: Path) -> Any:
    from companion.cli import main

    return CliRunner().invoke(main, ["density", "set", str(path), "--scenario", "paper-case-1", "--mesh",
                                     stack.endpoint, "--swarm", SWARM, "--operator-key", str(stack.operator_key),
                                     "--state-file", str(state_file), "--timeout", "3"])


def _maps(stack: Stack) -> list[dict[str, Any]]:
    return stack.records("map")
@pytest.mark.timeout(180)
def test_bad_maps_are_refused_and_the_swarm_keeps_its_map(covering: tuple[Stack, Any], tmp_path: Path) -> None:
    from sitl_mock.control import ControlClient

    stack, good = covering
    wait_until(lambda: (s := stack.status()) is not None and s.config_version == good.version, 10, 0.2)
    maps_before = len(_maps(stack))
    # 1. `ptzcov density set BAD`: each kind refused with exit 2 (nothing sent), naming file and field.
    for name, make, file_name, key, words in BAD_MAPS:
        d = tmp_path / name
        d.mkdir()
        res = _density_set(stack, make(d), tmp_path / "epoch.json")
        text = res.output + (res.stderr if res.stderr_bytes is not None else "")
        assert res.exit_code == 2, (name, res.exit_code, text)
        assert file_name in text and words in text, (name, text)
        if key:
            assert f"{file_name}: {key}:" in text, (name, text)
    # The real process too (the same refusal, from the console script's entry point).
    d = tmp_path / "proc"
    d.mkdir()
    bad = BAD_MAPS[5][1](d)  # negative scale
    proc = subprocess.run(python_argv("-m", "companion.cli", "density", "set", str(bad), "--scenario",
                                      "paper-case-1", "--mesh", stack.endpoint, "--swarm", SWARM, "--operator-key",
                                      str(stack.operator_key), "--state-file", str(tmp_path / "e2.json")),
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "neg.json: gaussian[0].scale" in proc.stderr, proc.stderr
    time.sleep(1.5)
    status = stack.status()
    assert status is not None and status.config_version == good.version, status
    assert len(_maps(stack)) == maps_before
    # 2. A map the mesh accepts (genuinely signed, valid wire format) but the engine refuses: the companion
    #    keeps the previous map, says so in its record, reports the old version and keeps covering.
    with ControlClient(stack.control_port) as cc:
        x0 = cc.truth(0)["x"]
        signed_bad = stack.op.publish_density(
            region=list(REGION), origin=ORIGIN, baseline=1000.0,
            density={"gaussian": [{"weight": 1.0, "center": [-150.0, 0.0], "scale": [-5.0, 20.0]}]})
        wait_until(lambda: any(e["event"] == "map_refused" and "scale" in e["detail"]
                                for e in stack.records("event")), 15, 0.2, message=lambda: stack.companion.tail())
        time.sleep(1.5)
        status = stack.status()
        assert status is not None and status.config_version == good.version != signed_bad.version, status
        assert status.mode == "coverage", status
        assert len(_maps(stack)) == maps_before
        truth = cc.truth(0)
        assert truth["behaviour"] == "offboard"
        assert truth["x"] > -5.0 and truth["x"] >= x0 - 2.0  # still drawn east by the old map, not west
    assert stack.companion.alive()


def _listeners() -> tuple[socket.socket, socket.socket]:
    udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    udp.bind(("127.0.0.1", 0))
    tcp = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    tcp.bind(("127.0.0.1", 0))
    tcp.listen(4)
    tcp.settimeout(0.5)
    udp.settimeout(0.5)
    return udp, tcp
@pytest.mark.timeout(120)
@pytest.mark.parametrize(
    ("change", "key"),
    [
        ({"mesh": {"operator_public_key": "not-a-key"}}, "mesh.operator_public_key"),
        ({"geofence": {"polygon": [[0, 0], [10, 10], [10, 0], [0, 10]]}}, "geofence.polygon"),
        ({"control": {"rate_hz": 0.0}}, "control.rate_hz"),
    ],
)
def test_bad_config_refused_before_any_mavlink_or_mesh_traffic(tmp_path: Path, change: dict[str, Any],
                                                                key: str) -> None:
    """A UDP socket where the autopilot would be and a TCP listener where the mesh router would be: the
    companion must exit 2 naming the key without one datagram sent or one connection attempted."""
    udp, tcp = _listeners()
    with udp, tcp:
        vport, mport = udp.getsockname()[1], tcp.getsockname()[1]
        tables: dict[str, dict[str, Any]] = {"vehicle": {"connection": f"udpout://127.0.0.1:{vport}"},
                                             "mesh": {"connect": [f"tcp/127.0.0.1:{mport}"]}}
        for table, items in change.items():
            tables[table] = {**tables.get(table, {}), **items}
        doc = good_config(**tables)
        path = tmp_path / "bad.toml"
        path.write_text(to_toml(doc))
        res = subprocess.run(python_argv("-m", "companion.cli", "companion", "--config", str(path)),
                             capture_output=True, text=True, timeout=60)
        assert res.returncode == 2, res.stderr
        assert f"bad.toml: {key}" in res.stderr, res.stderr
        with pytest.raises(TimeoutError):
            udp.recvfrom(4096)
        with pytest.raises(TimeoutError):
            tcp.accept()
