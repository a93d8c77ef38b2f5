"""One altitude reference for the swarm (issue 21 item 7): z = relative_alt + (home AMSL − origin AMSL), home
AMSL from HOME_POSITION or configured per drone, and a home that moves in flight is followed and flagged."""

from __future__ import annotations

from typing import Any

import pymap3d
import pytest

from companion.vehicle.frames import GeodeticOrigin
from companion.vehicle.home import swarm_z
from companion.vehicle.state import StateTracker

from .fakes import FakeMsg

ORIGIN = GeodeticOrigin(47.397742, 8.545594, 488.0)
LAT, LON, _ = pymap3d.enu2geodetic(10.0, 20.0, 0.0, ORIGIN.lat_deg, ORIGIN.lon_deg, ORIGIN.alt_m)


def _gpi(relative_alt_m: float, amsl_m: float) -> FakeMsg:
    return FakeMsg("GLOBAL_POSITION_INT", lat=round(LAT * 1e7), lon=round(LON * 1e7), alt=round(amsl_m * 1000),
                   relative_alt=round(relative_alt_m * 1000), vx=0, vy=0, vz=0, hdg=0)


def _home(amsl_m: float) -> FakeMsg:
    return FakeMsg("HOME_POSITION", altitude=round(amsl_m * 1000))


def _hb(armed: bool) -> FakeMsg:
    return FakeMsg("HEARTBEAT", base_mode=(128 if armed else 0) | 1, custom_mode=0, system_status=4)


def _tracker(**kw: Any) -> StateTracker:
    return StateTracker(ORIGIN, **kw)


def test_z_is_relative_alt_plus_the_homes_height_above_the_origin() -> None:
    assert swarm_z(40.0, 492.0, 488.0) == 44.0
    assert swarm_z(40.0, 485.0, 488.0) == 37.0
    tr = _tracker()
    tr.update(_gpi(40.0, 532.0))  # home 4 m above the origin's ground, 40 m above home
    s = tr.snapshot()
    assert s.has_position and s.z_m is None and not s.home_known  # no home yet: z is unknown
    assert s.relative_alt_m == pytest.approx(40.0)
    tr.update(_home(492.0))
    s = tr.snapshot()
    assert s.z_m == pytest.approx(44.0) and s.home_source == "HOME_POSITION" and s.home_amsl_m == 492.0
    tr.update(_gpi(12.5, 504.5))
    assert tr.snapshot().z_m == pytest.approx(16.5)


def test_a_configured_home_overrides_the_biased_home_position() -> None:
    tr = _tracker(home_amsl_m=485.0)  # surveyed: the launch point is 3 m below the origin's ground
    tr.update(_gpi(30.0, 517.5))  # GPS 2.5 m high: HOME_POSITION says 487.5
    assert tr.snapshot().z_m is None  # the stack's relative_alt is above home only once it has one
    tr.update(_home(487.5))
    s = tr.snapshot()
    assert s.z_m == pytest.approx(27.0) and s.home_source == "configured" and s.vehicle_home_amsl_m == 487.5


@pytest.mark.parametrize("configured", [None, 490.0])
def test_a_home_that_moves_in_flight_is_followed_and_flagged(configured: float | None) -> None:
    tr = _tracker(home_amsl_m=configured)
    tr.update(_home(491.0))  # on the ground, disarmed
    ground = [tr.update(_home(491.3)), tr.update(_home(491.1))]  # GPS settling: the stack re-homes
    assert all(c is not None and not c.in_flight and not c.warn for c in ground)
    tr.update(_hb(True))
    reset = tr.update(_home(491.2))  # the arming reset: expected, not in flight
    assert reset is not None and reset.at_arming and not reset.in_flight and not reset.warn
    home0 = tr.snapshot().home_amsl_m
    assert home0 is not None and home0 == (491.2 if configured is None else 490.0)  # the configured value stands as given
    tr.update(_gpi(30.0, 521.2))
    z0 = tr.snapshot().z_m
    moved = tr.update(_home(497.2))  # a ground station's DO_SET_HOME in the air: relative_alt drops by 6 m
    assert moved is not None and moved.in_flight and moved.warn and moved.delta_m == pytest.approx(6.0)
    tr.update(_gpi(24.0, 521.2))
    assert tr.snapshot().z_m == pytest.approx(z0)  # the drone did not move, nor does its z
    assert moved.home_amsl_m == pytest.approx(home0 + 6.0)
    small = tr.update(_home(497.5))
    assert small is not None and small.in_flight and not small.warn  # under HOME_CHANGE_WARN_M: followed, quiet


def test_the_tracker_still_builds_horizontal_position_without_a_home() -> None:
    tr = _tracker()
    tr.update(_gpi(5.0, 493.0))
    s = tr.snapshot()
    assert (s.x_m, s.y_m) == pytest.approx((10.0, 20.0), abs=0.02)
