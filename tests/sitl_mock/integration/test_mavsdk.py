"""MAVSDK (the independent real client) against the vehicle model, both flavours, as a subprocess."""

from __future__ import annotations

import asyncio
import json
import math
from collections.abc import AsyncIterator, Callable
from typing import Any, TypeVar

import pytest

from tests.harness import VehicleModel

mavsdk = pytest.importorskip("mavsdk")
from mavsdk.asyncio import Configuration, Mavsdk  # noqa: E402
from mavsdk.asyncio.plugins.action import ActionAsync  # noqa: E402
from mavsdk.asyncio.plugins.camera import CameraAsync  # noqa: E402
from mavsdk.asyncio.plugins.gimbal import ControlMode, GimbalAsync, GimbalMode, SendMode  # noqa: E402
from mavsdk.asyncio.plugins.mavlink_direct import MavlinkDirectAsync  # noqa: E402
from mavsdk.asyncio.plugins.offboard import OffboardAsync, VelocityNedYaw  # noqa: E402
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync  # noqa: E402
from mavsdk.component_type import ComponentType  # noqa: E402
from mavsdk.plugins.mavlink_direct.mavlink_direct import MavlinkMessage  # noqa: E402
from pymavlink.dialects.v20 import common as mavlink2  # noqa: E402

pytestmark = pytest.mark.timeout(120)

T = TypeVar("T")
# MAVSDK FlightMode values
HOLD, OFFBOARD = 3, 7


async def first(gen: AsyncIterator[T], pred: Callable[[T], bool] = lambda _: True, timeout_s: float = 10.0) -> T:
    async def run() -> T:
        async for x in gen:
            if pred(x):
                return x
        raise AssertionError("stream ended")

    try:
        return await asyncio.wait_for(run(), timeout_s)
    finally:
        await gen.aclose()  # type: ignore[attr-defined]


async def _fly(sp: VehicleModel, autopilot: str) -> dict[str, Any]:

    out: dict[str, Any] = {}
    cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(cfg) as m:
        await m.add_any_connection(f"udpin://127.0.0.1:{sp.ports[0]}")
        drone = await m.first_autopilot(10.0)
        assert drone is not None, "MAVSDK did not discover the autopilot"
        out["autopilot_type"] = int(await drone.autopilot_type())
        tel, act, off = TelemetryAsync(drone), ActionAsync(drone), OffboardAsync(drone)
        if autopilot == "ardupilot":
            # ArduPilot sends nothing but HEARTBEAT until asked (every SRn_ rate is 0 on Copter): a MAVSDK
            # user sets the rates (MAVSDK issues #2516, #2742; docs/sitl.md "Fidelity: stream tables")
            for set_rate in (tel.set_rate_position, tel.set_rate_attitude_euler, tel.set_rate_landed_state,
                             tel.set_rate_home, tel.set_rate_gps_info, tel.set_rate_battery):
                await set_rate(5.0)
            direct = MavlinkDirectAsync(drone)
            for mid in (mavlink2.MAVLINK_MSG_ID_SYS_STATUS, mavlink2.MAVLINK_MSG_ID_GIMBAL_DEVICE_ATTITUDE_STATUS):
                ack = await direct.send_command(MavlinkMessage(
                    "COMMAND_LONG", 245, 190, 1, 1, json.dumps({
                        "target_system": 1, "target_component": 1, "command": mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL,
                        "confirmation": 0, "param1": mid, "param2": 200_000, "param3": 0, "param4": 0, "param5": 0,
                        "param6": 0, "param7": 0})))
                assert json.loads(ack.fields_json)["result"] == mavlink2.MAV_RESULT_ACCEPTED, ack
        pos0 = await first(tel.subscribe_position())
        out["pos0"] = pos0
        out["mode0"] = int(await first(tel.subscribe_flight_mode()))
        out["landed0"] = int(await first(tel.subscribe_landed_state()))
        out["att0"] = await first(tel.subscribe_attitude_euler())
        await first(tel.subscribe_health(), lambda h: h.is_global_position_ok and h.is_home_position_ok)
        await act.set_takeoff_altitude(6.0)
        await act.arm()
        await act.takeoff()
        pos1 = await first(tel.subscribe_position(), lambda p: p.relative_altitude_m > 5.0, 20.0)
        out["climbed_to"] = pos1.relative_altitude_m
        await first(tel.subscribe_landed_state(), lambda s: int(s) == 2, 10.0)  # IN_AIR
        # offboard velocity: 2 m/s north for ~3 s
        await off.set_velocity_ned(VelocityNedYaw(2.0, 0.0, 0.0, 0.0))
        await off.start()
        out["mode_offboard"] = int(await first(tel.subscribe_flight_mode(), lambda f: int(f) == OFFBOARD))
        start = await first(tel.subscribe_position())
        await asyncio.sleep(3.0)
        end = await first(tel.subscribe_position())
        out["moved_north_m"] = (end.latitude_deg - start.latitude_deg) * 111_200.0
        out["moved_east_m"] = (end.longitude_deg - start.longitude_deg) * 111_200.0 * math.cos(
            math.radians(end.latitude_deg))
        await off.stop()
        out["mode_after_stop"] = int(await first(tel.subscribe_flight_mode(), lambda f: int(f) != OFFBOARD))
        # gimbal
        gim = GimbalAsync(drone)
        gl = await first(gim.subscribe_gimbal_list(), lambda g: len(g.gimbals) > 0)
        gid = gl.gimbals[0].gimbal_id
        await gim.take_control(gid, ControlMode.PRIMARY)
        await gim.set_angles(gid, 0.0, -45.0, 30.0, GimbalMode.YAW_FOLLOW, SendMode.ONCE)
        att = await first(gim.subscribe_attitude(),
                          lambda a: abs(a.euler_angle_forward.pitch_deg + 45.0) < 1.0
                          and abs(a.euler_angle_forward.yaw_deg - 30.0) < 1.0, 10.0)
        out["gimbal_forward"] = att.euler_angle_forward
        await gim.release_control(gid)
        cam = CameraAsync(drone)
        cl = await first(cam.subscribe_camera_list(), lambda c: len(c.cameras) > 0)
        out["camera"] = cl.cameras[0]
    return out


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_mavsdk_connect_arm_takeoff_offboard_gimbal_camera(vehicle_models: Callable[..., VehicleModel],
                                                          autopilot: str) -> None:
    sp = vehicle_models(autopilot=autopilot)
    out = asyncio.run(_fly(sp, autopilot))
    assert out["autopilot_type"] == (1 if autopilot == "px4" else 2)  # mavsdk Autopilot enum
    assert abs(out["pos0"].latitude_deg - 47.397742) < 1e-6
    assert abs(out["pos0"].relative_altitude_m) < 0.1
    assert out["landed0"] == 1  # ON_GROUND
    assert abs(out["att0"].roll_deg) < 1.0 and abs(out["att0"].pitch_deg) < 1.0
    assert out["climbed_to"] > 5.0
    assert out["mode_offboard"] == OFFBOARD
    assert 3.0 < out["moved_north_m"] < 8.0, out["moved_north_m"]
    assert abs(out["moved_east_m"]) < 0.5
    assert out["mode_after_stop"] != OFFBOARD
    assert abs(out["gimbal_forward"].roll_deg) < 1.0
    cam = out["camera"]
    assert cam.component_id == 100
    assert cam.horizontal_sensor_size_mm == pytest.approx(5.0)
    assert cam.vertical_sensor_size_mm == pytest.approx(3.0)
    assert (cam.horizontal_resolution_px, cam.vertical_resolution_px) == (640, 480)
    assert cam.focal_length_mm == pytest.approx(8.0)
