"""Each vehicle's ground, home and GPS altitude bias (docs/sitl.md, "Altitude"): every AMSL value it reports
carries the bias, relative_alt does not; the truth's z is the true height above the swarm origin's ground."""

from __future__ import annotations

import math

import pytest

from sitl_mock import SimConfig, VehicleConfig, messages
from sitl_mock.altitude import AMSL_BIAS_MAX_M, AltitudeModel, draw_bias_m
from sitl_mock.geometry import LocalTangentPlane
from sitl_mock.vehicle import Vehicle

ORIGIN_AMSL_M = 488.0


def _vehicle(autopilot: str = "px4", **cfg: object) -> tuple[Vehicle, list[float]]:
    clock = [0.0]
    vc = VehicleConfig(autopilot=autopilot, home_alt_m=ORIGIN_AMSL_M, **cfg)  # type: ignore[arg-type]
    return Vehicle(vc, SimConfig(), lambda: clock[0], LocalTangentPlane(47.397742, 8.545594, ORIGIN_AMSL_M)), clock


def test_reported_amsl_values_carry_the_bias_and_relative_alt_does_not() -> None:
    v, _ = _vehicle(ground_m=4.0, amsl_bias_m=-2.5)
    v.af.d = -30.0  # 30 m above its launch ground
    gpi, home, gps = messages.global_position(v), messages.home_position(v), messages.gps_raw(v)
    assert home.altitude == round((ORIGIN_AMSL_M + 4.0 - 2.5) * 1000)
    assert gpi.alt == pytest.approx((ORIGIN_AMSL_M + 34.0 - 2.5) * 1000, abs=20)
    assert gps.alt == pytest.approx((ORIGIN_AMSL_M + 34.0 - 2.5) * 1000, abs=20)
    assert gpi.relative_alt == 30000  # alt − home: the bias cancels
    tr = v.truth()
    assert tr["z"] == pytest.approx(34.0) and tr["relative_alt"] == pytest.approx(30.0)
    assert tr["alt_amsl"] == pytest.approx(ORIGIN_AMSL_M + 34.0, abs=0.02)  # the truth has no bias
    assert (tr["ground_m"], tr["amsl_bias_m"], tr["home_amsl"]) == (4.0, -2.5, ORIGIN_AMSL_M + 4.0)


def test_drawn_bias_is_seeded_and_within_three_metres() -> None:
    biases = [draw_bias_m(seed) for seed in range(200)]
    assert all(abs(b) <= AMSL_BIAS_MAX_M for b in biases)
    assert max(biases) > 2.0 and min(biases) < -2.0  # spread over the range, not one value
    assert draw_bias_m(7) == draw_bias_m(7)
    a, _ = _vehicle(amsl_bias_m=None, seed=7)
    b, _ = _vehicle(amsl_bias_m=None, seed=8)
    assert a.alt.bias_m == draw_bias_m(7) and a.alt.bias_m != b.alt.bias_m


def test_px4_takeoff_altitude_is_amsl_in_the_vehicles_own_biased_frame() -> None:
    v, _ = _vehicle(ground_m=-3.0, amsl_bias_m=2.0)
    v.af.armed, v.af.landed = True, True
    home = messages.home_position(v).altitude / 1000.0
    assert v.autopilot.takeoff(home + 20.0) == 0
    assert v.nav.takeoff_alt_m == pytest.approx(20.0)  # 20 m above home, whatever the bias


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_do_set_home_in_flight_moves_home_and_relative_alt_with_it(autopilot: str) -> None:
    v, _ = _vehicle(autopilot, ground_m=2.0, amsl_bias_m=1.0)
    v.af.armed, v.af.landed, v.af.d = True, False, -25.0
    before = messages.home_position(v).altitude
    assert v.set_home((0.0, 0.0, 0.0, 0.0, math.nan, math.nan, before / 1000.0 + 6.0)) == 0
    assert messages.home_position(v).altitude == before + 6000
    assert messages.global_position(v).relative_alt == 19000  # alt − the new home
    assert v.truth()["z"] == pytest.approx(27.0)  # the vehicle did not move
    assert v.set_home((1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)) == 0  # here
    assert messages.global_position(v).relative_alt == 0
    assert v.set_home((0.0,) + (math.nan,) * 6) != 0  # neither here nor an altitude: refused


def test_arming_puts_home_where_the_vehicle_stands() -> None:
    v, _ = _vehicle(amsl_bias_m=0.0)
    v.alt.set_home_reported(ORIGIN_AMSL_M + 10.0)  # moved while disarmed
    assert v.io.commands._arm((1.0, 0.0, 0, 0, 0, 0, 0)) == 0
    assert messages.home_position(v).altitude == round(ORIGIN_AMSL_M * 1000)


def test_non_finite_inputs_are_refused() -> None:
    with pytest.raises(ValueError, match="ground_m"):
        AltitudeModel(ORIGIN_AMSL_M, math.nan)
    with pytest.raises(ValueError, match="home altitude"):
        AltitudeModel(ORIGIN_AMSL_M).set_home_reported(math.inf)


def test_camera_ground_is_the_origins_level() -> None:
    v, _ = _vehicle(ground_m=5.0)
    v.af.d = -20.0
    centre = v.image_centre()  # camera at nadir by default: straight below, 25 m above the origin's ground
    assert centre is not None and centre[2] == pytest.approx(ORIGIN_AMSL_M, abs=0.01)
