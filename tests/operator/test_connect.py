"""The operator's configuration (``companion.operator.connect``): paths, defaults, the command line over the
file, errors naming the file and key."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
from click.testing import CliRunner

from companion.cli import main
from companion.operator.connect import load_settings, read_config
from companion.operator.errors import OperatorError


def write(path: Path, data: Any) -> Path:
    path.write_text(data if isinstance(data, str) else json.dumps(data))
    return path


def invoke(args: list[str], env: dict[str, str] | None = None) -> Any:
    return CliRunner().invoke(main, args, catch_exceptions=False, env=env)


# ------------------------------------------------------------------------------------ operator config
def test_config_paths_are_relative_to_the_file_and_the_command_line_wins(tmp_path: Path) -> None:
    cfg = write(tmp_path / "op.toml", """
mesh = ["tls/10.0.0.1:7447", "tls/10.0.0.2:7447"]
swarm = "alpha"
operator_key = "keys/operator.key"
timeout_s = 2.5
scenario = "paper-case-2"
[tls]
ca = "pki/ca.pem"
cert = "pki/operator.pem"
key = "pki/operator.key"
[origin]
lat_deg = 47.0
lon_deg = 8.0
alt_m = 400.0
""")
    s = read_config(cfg)
    assert s.endpoints == ("tls/10.0.0.1:7447", "tls/10.0.0.2:7447") and s.swarm == "alpha"
    assert s.operator_key == tmp_path / "keys/operator.key"
    assert s.tls is not None and s.tls.ca == str(tmp_path / "pki/ca.pem") and s.tls.mtls is True
    assert s.origin == (47.0, 8.0, 400.0) and s.scenario == "paper-case-2" and s.timeout_s == 2.5
    m = s.mesh_config()
    assert m.mode == "client" and m.connect == s.endpoints and m.tls == s.tls
    o = load_settings(cfg, mesh=("tcp/127.0.0.1:9",), swarm="beta", timeout_s=1.0)
    assert o.endpoints == ("tcp/127.0.0.1:9",) and o.swarm == "beta" and o.timeout_s == 1.0
    assert o.tls == s.tls  # untouched keys keep the file's values


def test_defaults_without_a_config() -> None:
    s = load_settings(None)
    assert s.endpoints == ("tcp/127.0.0.1:7447",) and s.swarm == "default" and s.operator_key is None


@pytest.mark.parametrize(("text", "field"), [
    ('swarm = "ok"\nmesh_endpoint = "x"\n', "mesh_endpoint"),
    ("mesh = 7\n", "mesh"),
    ('[tls]\nca = "a"\nmtls = "yes"\n', "tls.mtls"),
    ("[origin]\nlat_deg = 95.0\nlon_deg = 8.0\n", "origin.lat_deg"),
    ("timeout_s = -1\n", "timeout_s"),
])
def test_bad_config_names_the_file_and_key(tmp_path: Path, text: str, field: str) -> None:
    cfg = write(tmp_path / "op.toml", text)
    with pytest.raises(OperatorError) as err:
        read_config(cfg)
    assert str(cfg) in err.value.message and field in err.value.message
    r = invoke(["status", "--config", str(cfg)])
    assert r.exit_code == 2 and field in r.stderr


def test_bad_swarm_name_is_refused_before_connecting() -> None:
    r = invoke(["status", "--swarm", "no spaces"])
    assert r.exit_code == 2 and "invalid swarm name" in r.stderr
