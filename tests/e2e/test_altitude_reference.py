"""One altitude reference for the swarm, end to end (issue 21 item 7): vehicles launched from ground 4 m
below to 4 m above the origin's (``--ground-m``), each with a GPS altitude bias of up to ±3 m
(``--amsl-bias-m random``), fly the 3-D-avoidance scenario with a narrow altitude band. The monitor judges
them by the truth: the true height above the origin's ground. With HOME_POSITION's home and no bias z is
exact; with a bias only the surveyed home (``--home-amsl surveyed``, vehicle.home_amsl_m) makes it so."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.e2e.conftest import run_sim

SCENARIO = Path(__file__).with_name("uneven-ground.toml")
GROUND = ("--ground-m", "-4,4,-3,2")
R_3D = 30.0
BAND = (30.0, 90.0)


def _judge(data: dict) -> None:
    assert data["mode"] == "full"
    assert data["violations"] == []  # no pair closer than r in 3-D, every drone inside the band while covering
    assert data["min_separation_m"]["3d"] > R_3D
    for d in data["drones"]:
        assert d["tick_rate_hz"] > 5.0, d  # the companions ran their control loops
        assert BAND[0] - 0.5 <= d["final"]["z"] <= BAND[1] + 0.5, d  # the truth's z: above the origin's ground


@pytest.mark.timeout(220)
def test_uneven_ground_with_home_position_keeps_the_band_and_3d_separation(tmp_path: Path) -> None:
    _judge(run_sim(str(SCENARIO), tmp_path / "run", *GROUND, duration_s=120.0, timeout_s=200.0))


@pytest.mark.timeout(220)
def test_uneven_ground_and_gps_bias_with_surveyed_homes_on_ardupilot(tmp_path: Path) -> None:
    data = run_sim(str(SCENARIO), tmp_path / "run", *GROUND, "--amsl-bias-m", "random", "--home-amsl", "surveyed",
                   "--autopilot", "ardupilot", duration_s=120.0, timeout_s=200.0)
    _judge(data)
    configs = [(tmp_path / "run" / "config" / f"drone-{i}.toml").read_text() for i in (1, 2, 3, 4)]
    assert all("home_amsl_m" in c for c in configs)
