"""The companion configuration: every key checked, errors name the key, nothing half loaded."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from companion.coverage.scenario import Scenario
from companion.node.config import ConfigError, load_config, parse_config
from companion.sim.configs import companion_config, to_toml, write_companion_config
from tests.node.helpers import good_config


def test_good_config_loads_with_units() -> None:
    c = parse_config(good_config(limits={"max_yaw_rate_deg_s": 45.0}), "d.toml")
    assert c.drone_id == 3 and c.swarm == "alpha"
    assert c.free == frozenset({"x", "y", "z", "pan", "tilt"})
    assert c.limits.max_yaw_rate_rad_s == pytest.approx(math.radians(45.0))
    assert c.avoidance is not None and c.avoidance.R_m == 35.0
    assert c.flight.takeoff_altitude_m == 40.0
    assert c.geofence.area == pytest.approx(440.0 * 440.0)


@pytest.mark.parametrize(
    ("change", "key"),
    [
        ({"drone": {"id": 0}}, "drone.id"),
        ({"drone": {"free": ["x", "q"]}}, "drone.free"),
        ({"drone": {"colour": "red"}}, "drone.colour"),
        ({"vehicle": {"connection": "carrier-pigeon://x"}}, "vehicle.connection"),
        ({"vehicle": {"setpoint_rate_hz": 2.0}}, "vehicle.setpoint_rate_hz"),
        ({"limits": {"altitude_m": [50.0, 10.0]}}, "limits.altitude_m"),
        ({"limits": {"max_speed_m_s": float("nan")}}, "limits.max_speed_m_s"),
        ({"avoidance": {"R": 10.0}}, "avoidance.R"),
        ({"geofence": {"polygon": [[0, 0], [1, 1]]}}, "geofence.polygon"),
        ({"origin": {"lat_deg": 123.0}}, "origin.lat_deg"),
        ({"flight": {"takeoff_altitude_m": 500.0}}, "flight.takeoff_altitude_m"),
        ({"mesh": {"mode": "telepathy"}}, "mesh.mode"),
        ({"mesh": {"bogus": 1}}, "mesh.bogus"),
        ({"camera": {"sensor_length_mm": 3.0}}, "camera.pixels_length"),
        ({"vehicle": {"failsafe_override": True}}, "vehicle.failsafe_override"),  # must name what it overrides
        ({"vehicle": {"failsafe_override": "COM_OBL_RC_ACT"}}, "vehicle.failsafe_override"),
        ({"vehicle": {"failsafe_override": ["COM_OBL_RC_ACT", "COM_OBL_ACT"]}}, "vehicle.failsafe_override"),
    ],
)
def test_bad_values_are_refused_naming_the_key(change: dict, key: str) -> None:
    with pytest.raises(ConfigError) as err:
        parse_config(good_config(**change), "d.toml")
    assert err.value.key == key, str(err.value)
    assert str(err.value).startswith(f"d.toml: {key}")


def test_failsafe_override_names_the_parameters_it_overrides() -> None:
    assert parse_config(good_config(), "d.toml").vehicle.failsafe_override == ()
    assert parse_config(good_config(vehicle={"failsafe_override": False}), "d.toml").vehicle.failsafe_override == ()
    c = parse_config(good_config(vehicle={"failsafe_override": ["GF_ACTION", "COM_OBL_RC_ACT"]}), "d.toml")
    assert c.vehicle.failsafe_override == ("GF_ACTION", "COM_OBL_RC_ACT")
    with pytest.raises(ConfigError, match=r"vehicle\.failsafe_override: must list the parameters .*COM_OBL_RC_ACT"):
        parse_config(good_config(vehicle={"failsafe_override": True}), "d.toml")
    with pytest.raises(ConfigError, match=r"'COM_OBL_ACT' is not a checked parameter"):
        parse_config(good_config(vehicle={"failsafe_override": ["COM_OBL_ACT"]}), "d.toml")


def test_missing_tables_and_unknown_tables_are_refused() -> None:
    doc = good_config()
    del doc["geofence"]
    with pytest.raises(ConfigError, match="geofence: is required"):
        parse_config(doc, "d.toml")
    with pytest.raises(ConfigError, match="surprise: is not a known key"):
        parse_config({**good_config(), "surprise": {}}, "d.toml")
    doc = good_config()
    del doc["mesh"]["operator_public_key"]
    with pytest.raises(ConfigError, match=r"mesh\.operator_public_key"):
        parse_config(doc, "d.toml")


def test_file_errors(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="cannot be read"):
        load_config(tmp_path / "nope.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[drone\nid = 1")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(bad)


def test_sim_writes_loadable_configs(tmp_path: Path) -> None:
    from mesh.signing import generate_keypair

    sc = Scenario.load("paper-case-4")
    generate_keypair(tmp_path / "op")  # the companion reads the operator key while checking its file
    for rank, d in enumerate(sc.drones):
        doc = companion_config(sc, d, connection=f"udpin://127.0.0.1:{15000 + rank}", mesh_endpoint="tcp/127.0.0.1:1",
                               swarm="sim", operator_pub=tmp_path / "op.pub", record_path=tmp_path / "r.jsonl",
                               time_scale=2.0, rate_hz=None, rank=rank)
        c = load_config(write_companion_config(tmp_path / f"d{d.id}.toml", doc))
        assert c.drone_id == d.id and c.free == d.free and c.time_scale == 2.0
        assert c.mesh["time_scale"] == 2.0
        assert c.avoidance == sc.avoidance
        assert c.limits == d.limits
        assert c.flight.takeoff_altitude_m == d.initial.z
        assert c.geofence.contains(sc.region)


def test_toml_writer_round_trips() -> None:
    import tomllib

    doc = {"a": {"s": 'x "y"', "f": 0.1, "i": 3, "b": True, "l": [[1.5, 2], [3, 4]], "t": {"k": 1}}}
    assert tomllib.loads(to_toml(doc)) == {"a": {"s": 'x "y"', "f": 0.1, "i": 3, "b": True,
                                                  "l": [[1.5, 2], [3, 4]], "t": {"k": 1}}}
