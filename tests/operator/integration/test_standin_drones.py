"""The operator CLI against a real Zenoh router process and stand-in drone processes (mesh's DroneMeshNode).

One router and three drones per module (drone 3 refuses `land`), plus a silent drone in a second swarm.
"""

from __future__ import annotations

import json
import math
import re
import subprocess
import sys
import threading
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from click.testing import CliRunner

from companion.cli import main
from mesh import MeshConfig, generate_keypair, keys, open_session
from tests.harness import ChildProcess, child_env, running, wait_until
from tests.operator.helpers import ROOT, free_port, start_drone, start_router

pytestmark = pytest.mark.timeout(120)


class Swarm:
    def __init__(self, endpoint: str, name: str, key: Path, pub: Path, state: Path) -> None:
        self.endpoint, self.name, self.key, self.pub, self.state = endpoint, name, key, pub, state
        self.drones: dict[int, ChildProcess] = {}

    def args(self, *cmd: str, timeout_s: float = 5.0) -> list[str]:
        return [*cmd, "--mesh", self.endpoint, "--swarm", self.name, "--operator-key", str(self.key),
                "--state-file", str(self.state), "--timeout", str(timeout_s)]

    def mesh_cfg(self) -> dict[str, Any]:
        return {"swarm": self.name, "mode": "client", "connect": [self.endpoint], "lease_ms": 1000,
                "operator_public_key": str(self.pub)}


@pytest.fixture(scope="module")
def kids() -> Iterator[list[ChildProcess]]:
    with running() as procs:
        yield procs


@pytest.fixture(scope="module")
def endpoint(kids: list[ChildProcess]) -> str:
    ep = f"tcp/127.0.0.1:{free_port()}"
    start_router(kids, ep)
    return ep


@pytest.fixture(scope="module")
def keypair(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, Path]:
    d = tmp_path_factory.mktemp("opkeys")
    k, p = generate_keypair(d / "operator")
    return k, p, d / "epoch.json"


@pytest.fixture(scope="module")
def swarm(kids: list[ChildProcess], endpoint: str, keypair: tuple[Path, Path, Path]) -> Swarm:
    sw = Swarm(endpoint, f"op-{uuid.uuid4().hex[:8]}", *keypair)
    for i in (1, 2, 3):
        sw.drones[i] = start_drone(kids, i, sw.mesh_cfg(), *(["--refuse", "land"] if i == 3 else []))
    return sw


def invoke(args: list[str]) -> Any:
    return CliRunner().invoke(main, args, catch_exceptions=False)


def density_events(d: ChildProcess) -> list[list[int]]:
    return [e["density"] for e in d.events() if "density" in e]


def test_start_all_gets_every_ack(swarm: Swarm) -> None:
    r = invoke(swarm.args("start", "--all"))
    assert r.exit_code == 0, r.output
    for i, d in swarm.drones.items():
        assert re.search(rf"│\s+{i}\s+│\s+accepted", r.stdout), r.stdout
        assert {"cmd": "start"} in d.events()


def test_refusal_exits_1_and_names_the_drone(swarm: Swarm) -> None:
    r = invoke(swarm.args("land", "--all"))
    assert r.exit_code == 1, r.output
    assert re.search(r"│\s+3\s+│\s+REFUSED\s+│\s+land refused by test", r.stdout), r.stdout
    assert re.search(r"│\s+1\s+│\s+accepted", r.stdout)


def test_command_to_absent_drone_times_out(swarm: Swarm) -> None:
    r = invoke(swarm.args("hold", "--drone", "2", "--drone", "9", timeout_s=1.0))
    assert r.exit_code == 3, r.output
    assert re.search(r"│\s+9\s+│\s+NO ANSWER", r.stdout)
    assert re.search(r"│\s+2\s+│\s+accepted", r.stdout)


def test_silent_drone_times_out(kids: list[ChildProcess], endpoint: str, keypair: tuple[Path, Path, Path]) -> None:
    quiet = Swarm(endpoint, f"quiet-{uuid.uuid4().hex[:8]}", *keypair)
    d = start_drone(kids, 7, quiet.mesh_cfg(), "--no-ack")
    r = invoke(quiet.args("start", "--all", timeout_s=1.0))
    assert r.exit_code == 3, r.output
    assert re.search(r"│\s+7\s+│\s+NO ANSWER", r.stdout)
    wait_until(lambda: {"cmd": "start"} in d.events(), 3.0, message="the command to reach the drone")


def test_no_drone_on_the_mesh_is_exit_3(endpoint: str, keypair: tuple[Path, Path, Path]) -> None:
    empty = Swarm(endpoint, f"empty-{uuid.uuid4().hex[:8]}", *keypair)
    r = invoke(empty.args("rtl", "--all", timeout_s=1.0))
    assert r.exit_code == 3
    assert "no drone is on the mesh" in r.stderr


def test_status_json_shows_every_drone(swarm: Swarm) -> None:
    r = invoke(swarm.args("status", "--json"))
    assert r.exit_code == 0, r.output
    doc = json.loads(r.stdout)
    by_id = {d["id"]: d for d in doc["drones"]}
    assert set(by_id) == {1, 2, 3}
    for i, d in by_id.items():
        assert d["alive"] is True
        assert d["x"] == pytest.approx(10.0 * i) and d["z"] == pytest.approx(40.0 + i)
        assert d["yaw_deg"] == pytest.approx(30.0)
        assert d["footprint_area_m2"] == pytest.approx(256.0)
        assert d["cost_share"] == pytest.approx(100.0 * i)
        assert d["link"]["mavlink_age_s"] == pytest.approx(0.1)


def test_status_as_a_real_ptzcov_process(swarm: Swarm) -> None:
    exe = Path(sys.executable).with_name("ptzcov")
    argv = [str(exe)] if exe.exists() else [sys.executable, "-m", "companion.cli"]
    p = subprocess.run([*argv, "status", "--mesh", swarm.endpoint, "--swarm", swarm.name], capture_output=True,
                       text=True, timeout=60, env=child_env(), cwd=ROOT)
    assert p.returncode == 0, p.stderr
    assert "3 drone(s)" in p.stdout
    for i in (1, 2, 3):
        assert re.search(rf"│\s+{i}\s+│\s+\S+\s+│\s+{10 * i}\.0, {-5 * i}\.0, {40 + i}\.0", p.stdout), p.stdout


def test_density_set_bad_is_not_published_good_reaches_every_drone(swarm: Swarm, tmp_path: Path) -> None:
    heard: list[bytes] = []
    lock = threading.Lock()

    def on(sample: Any) -> None:
        with lock:
            heard.append(sample.payload.to_bytes())

    before = {i: density_events(d) for i, d in swarm.drones.items()}
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"gaussian": [{"weight": 1.0, "center": [0, 0], "scale": [0, 20]}]}))
    good = tmp_path / "good.json"
    good.write_text(json.dumps({"gaussian": [{"weight": 2.0, "center": [30, -10], "scale": [25, 25]}]}))
    cfg = MeshConfig(swarm=swarm.name, mode="client", connect=(swarm.endpoint,), lease_ms=1000)
    with open_session(cfg) as s:
        sub = s.declare_subscriber(keys.density_key(swarm.name), on)
        try:
            r = invoke(swarm.args("density", "set", str(bad), "--scenario", "paper-case-2"))
            assert r.exit_code == 2, r.output
            assert str(bad) in r.stderr and "gaussian[0].scale" in r.stderr
            assert "nothing was published" in r.stderr
            r2 = invoke(swarm.args("density", "set", str(good), "--scenario", "paper-case-2"))
            assert r2.exit_code == 0, r2.output
            wait_until(lambda: len(heard) >= 1, 5.0)
        finally:
            sub.undeclare()
    assert len(heard) == 1, "only the good map was published"
    m = re.search(r"published density configuration (\d+)\.(\d+)", r2.stdout)
    assert m, r2.stdout
    version = [int(m.group(1)), int(m.group(2))]
    for i, d in swarm.drones.items():
        def adopted(d: ChildProcess = d) -> bool:
            return version in density_events(d)

        wait_until(adopted, 5.0, message=lambda: f"drone {i}: {d.events()[-3:]}")  # noqa: B023 (called at once)
        assert density_events(d)[: len(before[i])] == before[i]
        assert density_events(d)[len(before[i]):] == [version], "the refused map never reached a drone"


def test_density_show_reads_it_back_and_renders(swarm: Swarm, tmp_path: Path) -> None:
    doc = tmp_path / "doc.toml"
    doc.write_text("[[density.gaussian]]\nweight = 1.5\ncenter = [0.0, 0.0]\nscale = [40.0, 30.0]\n"
                   "[objective]\nbaseline = 500.0\ntarget_coverage = 0.9\n")
    r = invoke(swarm.args("density", "set", str(doc), "--scenario", "paper-case-2"))
    assert r.exit_code == 0, r.output
    png = tmp_path / "map.png"
    r = invoke(swarm.args("density", "show", "--json", "--png", str(png)))
    assert r.exit_code == 0, r.output
    shown = json.loads(r.stdout)
    assert shown["verified"] is True
    assert shown["density"] == {"gaussian": [{"weight": 1.5, "center": [0.0, 0.0], "scale": [40.0, 30.0]}]}
    assert shown["obj"] == {"baseline": 500.0} and shown["target"] == 0.9
    assert shown["region"] == [[-200.0, -200.0], [200.0, -200.0], [200.0, 200.0], [-200.0, 200.0]]
    # area of interest: 1.5·exp(−ρ²) ≥ e⁻¹ (the default threshold) is the ellipse ρ² ≤ 1 + ln 1.5
    assert shown["aoi_area_m2"] == pytest.approx(math.pi * 40 * 30 * (1 + math.log(1.5)), rel=0.01)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_view_angle_set_and_clear_reach_the_drone(swarm: Swarm) -> None:
    r = invoke(swarm.args("view-angle", "set", "--drone", "1", "--yaw-deg", "90", "--gain", "0.5"))
    assert r.exit_code == 0, r.output
    d1 = swarm.drones[1]

    def got_set() -> bool:
        return any("view_angle" in e and e["view_angle"]["yaw"] is not None
                   and abs(e["view_angle"]["yaw"] - math.pi / 2) < 1e-12 and e["view_angle"]["gain"] == 0.5
                   for e in d1.events())

    wait_until(got_set, 5.0, message=lambda: d1.events()[-3:])
    r = invoke(swarm.args("view-angle", "clear", "--all"))
    assert r.exit_code == 0, r.output
    wait_until(lambda: d1.events()[-1] == {"view_angle": {"yaw": None, "pan": None, "tilt": None,
                                                                  "gain": None}}, 5.0)


def test_status_watch_refreshes_until_its_duration(swarm: Swarm) -> None:
    r = invoke(swarm.args("status", "--watch", "--interval", "0.2", "--duration", "1.5"))
    assert r.exit_code == 0, r.output
    assert "3 drone(s)" in r.stdout
    for i in (1, 2, 3):
        assert re.search(rf"│\s+{i}\s+│\s+\S+\s+│\s+{10 * i}\.0, {-5 * i}\.0", r.stdout), r.stdout
