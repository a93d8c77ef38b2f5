"""The companion as a real process against the vehicle model and a Zenoh router (loopback, free ports)."""

from __future__ import annotations

import json
import socket
import statistics
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from companion.sim.configs import to_toml
from companion.sim.procs import free_port, python_argv
from tests.harness import FAST_CLIMB_PX4, ChildProcess, start_vehicle_model, wait_until
from tests.harness.proc import stop_all
from tests.node.helpers import good_config


def test_bad_config_exits_before_any_mavlink_traffic(tmp_path: Path) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as vehicle:
        vehicle.bind(("127.0.0.1", 0))
        vehicle.settimeout(1.0)
        port = vehicle.getsockname()[1]
        doc = good_config(vehicle={"connection": f"udpout://127.0.0.1:{port}"}, limits={"altitude_m": [50.0, 10.0]})
        path = tmp_path / "bad.toml"
        path.write_text(to_toml(doc))
        res = subprocess.run(python_argv("-m", "companion.cli", "companion", "--config", str(path)),
                             capture_output=True, text=True, timeout=60)
        assert res.returncode == 2
        assert "limits.altitude_m" in res.stderr
        with pytest.raises(TimeoutError):
            vehicle.recvfrom(4096)


@pytest.fixture
def stack(tmp_path: Path) -> Iterator[dict]:
    """sitl_mock (1 PX4 vehicle) + router + one companion (drone 1) + an operator client."""
    from mesh import MeshConfig, OperatorClient, load_private_key
    from mesh.signing import generate_keypair

    children: list[ChildProcess] = []
    op = None
    try:
        sitl = start_vehicle_model(params=FAST_CLIMB_PX4, speed=1, local_port_base=0,
                                   log_path=tmp_path / "sitl.log")
        children.append(sitl.child)
        vport, control, mesh_port = sitl.port, sitl.control_port, free_port()
        endpoint = f"tcp/127.0.0.1:{mesh_port}"
        router = ChildProcess(python_argv("-m", "mesh.router", "--listen", endpoint), "router", tmp_path / "router.log")
        children.append(router)
        router.wait_ready("READY", 30)
        key, pub = generate_keypair(tmp_path / "operator")
        doc = good_config(
            drone={"id": 1}, vehicle={"connection": f"udpin://127.0.0.1:{vport}"},
            mesh={"swarm": "t", "connect": [endpoint], "operator_public_key": str(pub), "lease_ms": 1000},
            flight={"takeoff_altitude_m": 12.0}, record={"path": str(tmp_path / "rec.jsonl")},
            sim={"time_scale": 1.0},
        )
        cfg_path = tmp_path / "drone.toml"
        cfg_path.write_text(to_toml(doc))
        comp = ChildProcess(python_argv("-m", "companion.cli", "companion", "--config", str(cfg_path)), "companion",
                            tmp_path / "companion.log")
        children.append(comp)
        op = OperatorClient(MeshConfig(swarm="t", mode="client", connect=(endpoint,), time_scale=1.0),
                            load_private_key(key)).open()
        yield {"op": op, "control": control, "companion": comp, "record": tmp_path / "rec.jsonl", "dir": tmp_path}
    finally:
        if op is not None:
            op.close()
        stop_all([c for c in children if c.name == "companion"])
        stop_all([c for c in children if c.name != "companion"])


@pytest.mark.timeout(120)
def test_start_cover_refuse_bad_map_and_shut_down_holding(stack: dict) -> None:
    from sitl_mock.control import ControlClient

    op, comp = stack["op"], stack["companion"]
    wait_until(lambda: 1 in op.alive_ids(timeout_s=0.3), 30, 0.2, message=lambda: comp.tail())
    region = [(-200.0, -200.0), (200.0, -200.0), (200.0, 200.0), (-200.0, 200.0)]
    origin = (47.397742, 8.545594, 488.0)
    op.publish_density(region=region, density={"gaussian": [{"weight": 1.0, "center": [30.0, 0.0],
                                                             "scale": [20.0, 20.0]}]},
                       origin=origin, baseline=1000.0, aoi_threshold=0.36787944, target_coverage=0.9)
    res = op.command("start", 1, timeout_s=10.0)
    assert res.acks and res.acks[1].accepted, res
    with ControlClient(stack["control"]) as cc:
        wait_until(lambda: cc.truth(0)["z"] > 11.0 and cc.truth(0)["behaviour"] == "offboard", 60, 0.2, message=lambda: comp.tail())
        x0 = cc.truth(0)["x"]
        wait_until(lambda: cc.truth(0)["x"] > x0 + 3.0, 30, 0.2, message=lambda: comp.tail())  # flies towards the density at x = 30
        # a map the engine refuses (zero scale) leaves the previous one in force: it keeps covering
        op.publish_density(region=region, density={"gaussian": [{"weight": 1.0, "center": [0.0, 0.0],
                                                                 "scale": [0.0, 20.0]}]},
                           origin=origin, baseline=1000.0)
        time.sleep(1.0)
        assert cc.truth(0)["behaviour"] == "offboard"
        assert comp.stop() == 0  # SIGTERM: clean exit
        truth = cc.truth(0)
        assert truth["mode"] in ("AUTO.LOITER", "HOLD"), truth["mode"]
        assert tuple(truth["gimbal_primary"]) != (1, 191)  # the gimbal was released
    recs = [json.loads(line) for line in stack["record"].read_text().splitlines() if line.strip()]
    events = [r for r in recs if r["type"] == "event"]
    assert any(e["event"] == "map_refused" and "scale" in e["detail"] for e in events)
    ticks = [r for r in recs if r["type"] == "tick"]
    assert len(ticks) > 20 and all(len(t["own"]) == 7 for t in ticks)
    # state comes from read-back: the recorded x rises as the vehicle flies
    assert ticks[-1]["own"][0] > ticks[0]["own"][0]
    # the grid locked onto the position telemetry: each setpoint left a few ms after the position it answers
    # reached the socket (the lead is 10 ms; a free grid is anywhere in 0–100 ms). At real time, not --speed 2:
    # there the lead is 5 ms, within the vehicle model's send jitter, and a clean-clone CI run once saw the
    # grid sit on both sides of the telemetry (every other setpoint a period late, 2 of 6 records locked)
    stats = [r for r in recs if r["type"] == "stats"]
    # judged over the covering records, most of them locked: a record is the value of its second's last
    # tick, and a tick whose position came 2 periods late runs free (None; a loaded CI run once ended so)
    covering = [r for r in stats if ticks[0]["t"] <= r["t"] <= ticks[-1]["t"]]
    locked = [r["phase_error_ms"] for r in covering if r["phase_error_ms"] is not None]
    assert covering and len(locked) > len(covering) / 2 and abs(locked[-1]) < 10.0, covering
    # the link's health goes in the record too: nothing is lost on loopback
    assert stats[-1]["link_loss_fraction"] < 0.05 and isinstance(stats[-1]["command_resends"], int), stats[-1]
    latencies = [t["telemetry_to_setpoint_ms"] for t in ticks[len(ticks) // 2:]]
    assert statistics.median(latencies) < 20.0, latencies
