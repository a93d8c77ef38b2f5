"""The companion and the swarm's one altitude reference (issue 21 item 7): the origin's altitude and a drone's
surveyed home in its configuration, no flight before a home altitude is known, take-off and RTL heights
counted from the drone's own home."""

from __future__ import annotations

import asyncio
import math
import tomllib
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pytest

from companion.coverage.scenario import Scenario
from companion.node.config import ConfigError, parse_config
from companion.node.states import FlightState, status_mode
from companion.sim.configs import companion_config, to_toml
from tests.node.fakes import FakeLink, make_app
from tests.node.helpers import good_config


def test_the_origins_altitude_is_required() -> None:
    doc = good_config()
    del doc["origin"]["alt_m"]
    with pytest.raises(ConfigError, match=r"origin\.alt_m: is required: the swarm origin's ground altitude"):
        parse_config(doc, "d.toml")


def test_a_surveyed_home_altitude_is_read_and_checked() -> None:
    assert parse_config(good_config(), "d.toml").vehicle.home_amsl_m is None
    assert parse_config(good_config(vehicle={"home_amsl_m": 491.5}), "d.toml").vehicle.home_amsl_m == 491.5
    for bad in (math.nan, math.inf, 20000.0, "high"):
        with pytest.raises(ConfigError) as err:
            parse_config(good_config(vehicle={"home_amsl_m": bad}), "d.toml")
        assert err.value.key == "vehicle.home_amsl_m", str(err.value)


def test_the_sim_writes_a_surveyed_home_that_the_companion_reads(tmp_path: Path) -> None:
    sc = Scenario.load("paper-case-1")
    doc = companion_config(sc, sc.drones[0], connection="udpin://127.0.0.1:14540", mesh_endpoint="tcp/127.0.0.1:7447",
                           swarm="s", operator_pub=tmp_path / "op.pub", record_path=tmp_path / "r.jsonl",
                           time_scale=1.0, rate_hz=None, rank=0, home_amsl_m=492.0)
    doc["mesh"]["operator_public_key"] = "11" * 32
    assert parse_config(tomllib.loads(to_toml(doc)), "d.toml").vehicle.home_amsl_m == 492.0  # as the file has it


class _Acks:
    def __init__(self) -> None:
        self.acks: list[tuple[bool, str]] = []

    def ack(self, cmd: Any, accepted: bool, detail: str) -> None:
        self.acks.append((accepted, detail))


def test_start_is_refused_and_the_status_says_so_until_a_home_altitude_is_known(tmp_path: Path) -> None:
    link = FakeLink(z_m=None, home_known=False, relative_alt_m=0.0, in_air=False)
    app = make_app(tmp_path, link)
    app.state = FlightState.READY
    acks = _Acks()
    app.node.ack = acks.ack
    app._on_command(SimpleNamespace(action="start"))
    assert len(acks.acks) == 1 and not acks.acks[0][0] and "no home altitude" in acks.acks[0][1] and "vehicle.home_amsl_m" in acks.acks[0][1]
    assert app._actions.empty()
    assert status_mode(FlightState.READY, False, home_known=False) == "no_home"
    assert status_mode(FlightState.READY, False, home_known=True) == "idle"
    link.values.update(home_known=True, z_m=4.0)
    app._on_command(SimpleNamespace(action="start"))
    assert acks.acks[-1][0]


class _TakeoffLink(FakeLink):
    def __init__(self, **state: Any) -> None:
        super().__init__(**state)
        self.takeoffs: list[float] = []

    def takeoff(self, altitude_m: float, timeout_s: float) -> None:
        self.takeoffs.append(altitude_m)


@pytest.mark.parametrize(("ground_m", "above_home_m"), [(4.0, 36.0), (-3.0, 43.0)])
def test_takeoff_climbs_to_the_swarm_altitude_counted_from_the_drones_own_home(
        tmp_path: Path, ground_m: float, above_home_m: float) -> None:
    link = _TakeoffLink(z_m=ground_m, relative_alt_m=0.0, home_known=True, in_air=False)
    app = make_app(tmp_path, link)  # flight.takeoff_altitude_m = 40: the swarm's z, the altitude band's frame
    app.state = FlightState.READY
    app.gimbal = None
    asyncio.run(app._do("start", None))
    assert link.takeoffs == [pytest.approx(above_home_m)]
    assert app.state is FlightState.COVERING


def test_a_takeoff_altitude_below_the_drones_own_home_is_refused(tmp_path: Path) -> None:
    link = _TakeoffLink(z_m=39.0, relative_alt_m=0.0, home_known=True, in_air=False)  # launched from a 39 m roof
    app = make_app(tmp_path, link)
    app.state = FlightState.READY
    with pytest.raises(RuntimeError, match=r"takeoff_altitude_m 40 m is 1\.0 m above this drone's home"):
        asyncio.run(app._do("start", None))
    assert link.takeoffs == []
