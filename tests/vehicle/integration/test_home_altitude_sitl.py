"""One altitude reference for the swarm, against the real vehicle model (issue 21 item 7): vehicles launched
from ground 0, +4 and −3 m about the origin's, with a GPS altitude bias. z = relative_alt + (home AMSL −
origin AMSL) is the true height above the origin's ground with a surveyed home (vehicle.home_amsl_m),
and off by exactly the bias with HOME_POSITION's; a home moved in flight is followed and logged."""

from __future__ import annotations

import logging
from typing import Any

import pytest

from sitl_mock.control import ControlClient
from tests.harness import open_link, start_vehicle_model, wait_until
from tests.harness.vehicle_model import HOME

FLAVOURS = ["px4", "ardupilot"]
GROUNDS = (0.0, 4.0, -3.0)
BIASES = (2.5, -1.5, -3.0)
EXTRA = ("--ground-m", ",".join(map(str, GROUNDS)), "--amsl-bias-m", ",".join(map(str, BIASES)))


def _z(link: Any) -> float | None:
    z: float | None = link.state().z_m
    return z


@pytest.mark.timeout(90)
@pytest.mark.parametrize("autopilot", FLAVOURS)
def test_z_is_the_height_above_the_origins_ground_on_uneven_ground(autopilot: str) -> None:
    with start_vehicle_model(autopilot, instances=3, extra=EXTRA) as sitl, sitl.control() as cc:
        for i, (ground, bias) in enumerate(zip(GROUNDS, BIASES, strict=True)):
            truth = cc.truth(i)["z"]
            assert truth == pytest.approx(ground, abs=0.05)  # on its own ground, above or below the origin's
            with open_link(sitl, i, home_amsl_m=HOME[2] + ground) as surveyed:
                wait_until(lambda: _z(surveyed) is not None, 5.0, message="z with the surveyed home")
                assert _z(surveyed) == pytest.approx(truth, abs=0.1)  # exact
                assert surveyed.state().home_source == "configured"
            with open_link(sitl, i) as reported:
                wait_until(lambda: _z(reported) is not None, 5.0, message="z with HOME_POSITION's home")
                assert _z(reported) == pytest.approx(truth + bias, abs=0.1)  # HOME_POSITION carries the bias
                assert reported.state().home_source == "HOME_POSITION"


@pytest.mark.timeout(90)
@pytest.mark.parametrize("autopilot", FLAVOURS)
def test_takeoff_counts_from_home_and_a_home_moved_in_flight_is_followed_and_logged(
        autopilot: str, caplog: pytest.LogCaptureFixture) -> None:
    """Vehicle 2 (ground −3 m, GPS 3 m low): a take-off to 10 m above home ends 7 m above the origin's
    ground, whatever the bias (PX4's NAV_TAKEOFF altitude is AMSL in the vehicle's own frame). A ground
    station then moves the home 6 m up: relative_alt drops by 6 m, z does not, and the link warns."""
    with start_vehicle_model(autopilot, instances=3, extra=EXTRA, speed=2.0) as sitl, \
            open_link(sitl, 2, home_amsl_m=HOME[2] - 3.0, time_scale=2.0) as link, \
            ControlClient(sitl.control_port) as cc:
        link.check_failsafe(override=True)
        link.takeoff(10.0, timeout_s=40.0)
        wait_until(lambda: abs(cc.truth(2)["relative_alt"] - 10.0) < 0.3, 10.0, message="holding 10 m above home")
        truth = cc.truth(2)
        assert truth["z"] == pytest.approx(7.0, abs=0.3)
        assert _z(link) == pytest.approx(truth["z"], abs=0.3)
        with caplog.at_level(logging.INFO, logger="companion.vehicle.link"):
            reply = cc.set_home(2, alt_amsl=link.state().vehicle_home_amsl_m + 6.0)
            assert reply["result"] == 0
            wait_until(lambda: any("in flight" in r.getMessage() for r in caplog.records), 6.0,
                       message="the in-flight home change logged")
        warned = [r for r in caplog.records if "moved in flight" in r.getMessage()]
        assert warned and warned[0].levelno == logging.WARNING and getattr(warned[0], "event", "") == "home_changed"
        assert "+6.00 m" in warned[0].getMessage()
        wait_until(lambda: abs(link.state().relative_alt_m - 4.0) < 0.3, 3.0, message="relative_alt from the new home")
        assert _z(link) == pytest.approx(cc.truth(2)["z"], abs=0.3)  # followed: still the true height
