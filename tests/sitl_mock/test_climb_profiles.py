"""Take-off climb and landing descent rates by height, as the stacks' position controllers limit them
(docs/sitl.md, fidelity table): PX4 caps MPC_TKO_SPEED at MPC_Z_VEL_MAX_UP and applies it only below
MPC_LAND_ALT1; it lands at MPC_Z_VEL_MAX_DN above MPC_LAND_ALT1, blending to MPC_LAND_SPEED at MPC_LAND_ALT2.
ArduPilot lands at WPNAV_SPEED_DN (or LAND_SPEED_HIGH) above LAND_ALT_LOW, at LAND_SPEED below."""

from __future__ import annotations

import pytest

from sitl_mock import SimConfig, VehicleConfig
from sitl_mock.geometry import LocalTangentPlane
from sitl_mock.vehicle import Vehicle


def _vehicle(autopilot: str, **params: float) -> tuple[Vehicle, list[float]]:
    clock = [0.0]
    cfg = VehicleConfig(autopilot=autopilot, params=dict(params))  # type: ignore[arg-type]
    return Vehicle(cfg, SimConfig(), lambda: clock[0], LocalTangentPlane(47.0, 8.0, 400.0)), clock


def _rates(v: Vehicle, clock: list[float], heights_m: tuple[float, ...], climbing: bool,
           until_s: float = 120.0) -> dict[float, float]:
    """The vehicle's vertical speed (m/s, climb or descent as it moves) as it first passes each height."""
    seen: dict[float, float] = {}
    while clock[0] < until_s and len(seen) < len(heights_m):
        clock[0] += 0.02
        v.step(clock[0], 0.02)
        for h in heights_m:
            if h not in seen and (-v.af.d >= h if climbing else -v.af.d <= h):
                seen[h] = -v.af.vd if climbing else v.af.vd
    return seen


def test_px4_takeoff_climbs_at_mpc_tko_speed_capped_below_land_alt1_then_at_the_climb_limit() -> None:
    v, clock = _vehicle("px4", MPC_TKO_SPEED=4.0)  # above MPC_Z_VEL_MAX_UP (3): PX4 caps it
    v.af.armed, v.af.landed = True, True
    assert v.autopilot.takeoff(v.cfg.home_alt_m + 30.0) == 0
    rates = _rates(v, clock, climbing=True, heights_m=(6.0, 20.0))
    assert rates[6.0] == pytest.approx(3.0, abs=0.05)
    assert rates[20.0] == pytest.approx(3.0, abs=0.05)

    v, clock = _vehicle("px4")  # defaults: MPC_TKO_SPEED 1.5 below 10 m, MPC_Z_VEL_MAX_UP 3 above
    v.af.armed, v.af.landed = True, True
    assert v.autopilot.takeoff(v.cfg.home_alt_m + 30.0) == 0
    rates = _rates(v, clock, climbing=True, heights_m=(6.0, 20.0))
    assert rates[6.0] == pytest.approx(1.5, abs=0.05)
    assert rates[20.0] == pytest.approx(3.0, abs=0.05)


def _airborne(v: Vehicle, height_m: float) -> None:
    v.af.armed, v.af.landed, v.af.d = True, False, -height_m


def test_px4_lands_at_the_descent_limit_high_up_blending_to_mpc_land_speed() -> None:
    v, clock = _vehicle("px4", MPC_LAND_SPEED=3.0)  # above MPC_Z_VEL_MAX_DN (1.5): capped
    _airborne(v, 30.0)
    v.command_mode("AUTO.LAND")
    rates = _rates(v, clock, climbing=False, heights_m=(20.0, 3.0))
    assert rates[20.0] == pytest.approx(1.5, abs=0.05) and rates[3.0] == pytest.approx(1.5, abs=0.05)

    v, clock = _vehicle("px4")  # defaults: 1.5 above 10 m, 0.7 below 5 m, linear between
    _airborne(v, 30.0)
    v.command_mode("AUTO.LAND")
    rates = _rates(v, clock, climbing=False, heights_m=(20.0, 7.5, 3.0))
    assert rates[20.0] == pytest.approx(1.5, abs=0.05)
    assert 0.8 < rates[7.5] < 1.4  # on its way down the blend (the velocity lags the command a little)
    assert v.autopilot.land_descent_m_s(7.5, 1.5) == pytest.approx(1.1)  # halfway: MPC_LAND_ALT2..ALT1
    assert rates[3.0] == pytest.approx(0.7, abs=0.05)


def test_ardupilot_lands_at_wpnav_speed_dn_above_land_alt_low_then_at_land_speed() -> None:
    v, clock = _vehicle("ardupilot")
    _airborne(v, 30.0)
    v.command_mode("LAND")
    rates = _rates(v, clock, climbing=False, heights_m=(20.0, 3.0))
    assert rates[20.0] == pytest.approx(1.5, abs=0.05) and rates[3.0] == pytest.approx(0.5, abs=0.05)

    v, clock = _vehicle("ardupilot", LAND_SPEED_HIGH=100)
    _airborne(v, 30.0)
    v.command_mode("LAND")
    assert _rates(v, clock, climbing=False, heights_m=(20.0,))[20.0] == pytest.approx(1.0, abs=0.05)
