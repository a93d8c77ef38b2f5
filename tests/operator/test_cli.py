"""The operator CLI (``companion.operator.cli``) without a router process: usage errors, the operator key,
an unreachable mesh, the environment's config, a refused density file never published."""

from __future__ import annotations

import json
import threading
from pathlib import Path
from typing import Any

import pytest
from click.testing import CliRunner

from companion.cli import main
from mesh import DensityConfig, MeshConfig, generate_keypair, keys, load_public_key, open_session, verify
from tests.harness import wait_until
from tests.operator.helpers import free_port

ORIGIN = (47.397742, 8.545594, 488.0)


GAUSS = {"gaussian": [{"weight": 1.0, "center": [0.0, 0.0], "scale": [20.0, 20.0]}]}


def write(path: Path, data: Any) -> Path:
    path.write_text(data if isinstance(data, str) else json.dumps(data))
    return path


def invoke(args: list[str], env: dict[str, str] | None = None) -> Any:
    return CliRunner().invoke(main, args, catch_exceptions=False, env=env)


@pytest.fixture()
def key(tmp_path: Path) -> Path:
    return generate_keypair(tmp_path / "operator")[0]


# ------------------------------------------------------------------------------------ command line
@pytest.mark.parametrize("args", [["start"], ["hold", "--all", "--drone", "1"], ["view-angle", "set", "--drone", "1"],
                                  ["view-angle", "clear"], ["land", "--drone", "0"],
                                  ["view-angle", "set", "--drone", "1", "--pan-deg", "200"],
                                  ["status", "--watch", "--json"]])
def test_usage_errors_exit_2(args: list[str]) -> None:
    assert invoke(args).exit_code == 2


def test_commands_need_the_operator_key() -> None:
    r = invoke(["start", "--all", "--mesh", f"tcp/127.0.0.1:{free_port()}"])
    assert r.exit_code == 2 and "operator key" in r.stderr


def test_an_unreachable_mesh_exits_4(key: Path, tmp_path: Path) -> None:
    r = invoke(["start", "--all", "--mesh", f"tcp/127.0.0.1:{free_port()}", "--operator-key", str(key),
                "--state-file", str(tmp_path / "e.json")])
    assert r.exit_code == 4 and "cannot reach the mesh" in r.stderr


def test_environment_supplies_the_config(tmp_path: Path, key: Path) -> None:
    cfg = write(tmp_path / "op.toml", 'swarm = "bad name"\n')
    r = invoke(["status"], env={"PTZCOV_OPERATOR_CONFIG": str(cfg)})
    assert r.exit_code == 2 and "invalid swarm name" in r.stderr


def test_refused_density_file_is_never_published(tmp_path: Path, key: Path) -> None:
    """Listen on the density key (a peer session the CLI connects to): the refused file sends nothing,
    the good one afterwards arrives signed, so the listener demonstrably works."""
    port = free_port()
    listener = MeshConfig(swarm="unit", mode="peer", listen=(f"tcp/127.0.0.1:{port}",), lease_ms=1000)
    heard: list[tuple[str, bytes]] = []
    lock = threading.Lock()

    def on(sample: Any) -> None:
        with lock:
            heard.append((str(sample.key_expr), sample.payload.to_bytes()))

    bad = write(tmp_path / "bad.json", {"gaussian": [{"weight": -1.0, "center": [0, 0], "scale": [5, 5]}]})
    good = write(tmp_path / "good.json", GAUSS)
    op = write(tmp_path / "op.toml", f"""
mesh = "tcp/127.0.0.1:{port}"
swarm = "unit"
operator_key = "{key}"
state_file = "epoch.json"
[origin]
lat_deg = {ORIGIN[0]}
lon_deg = {ORIGIN[1]}
alt_m = {ORIGIN[2]}
[region]
polygon = [[-60, -60], [60, -60], [60, 60], [-60, 60]]
[objective]
baseline = 1000.0
""")
    common = ["--config", str(op)]
    with open_session(listener) as s:
        sub = s.declare_subscriber("ptzcov/unit/config/**", on)
        try:
            r = invoke(["density", "set", str(bad), *common])
            assert r.exit_code == 2
            assert f"{bad}: gaussian[0].weight" in r.stderr and "the drones keep their current map" in r.stderr
            r = invoke(["density", "set", str(good), "--no-wait", *common])
            assert r.exit_code == 0, r.output
            wait_until(lambda: len(heard) >= 1, 5.0)
        finally:
            sub.undeclare()
    assert len(heard) == 1
    k, data = heard[0]
    assert k == keys.density_key("unit")
    msg = verify(data, k, "density", [load_public_key(key.with_suffix(".pub"))])
    assert isinstance(msg, DensityConfig) and dict(msg.density) == GAUSS and msg.origin == ORIGIN
