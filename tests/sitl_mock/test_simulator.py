"""The vehicle model in the test process (``sitl_mock.Simulator``, ``sitl_mock.vehicle.Vehicle``): a pymavlink
client of an in-process simulator; every message builder, with wind and noise."""

from __future__ import annotations

import os
import time

import pytest

from companion.sim.procs import free_udp_block
from sitl_mock import SimConfig, Simulator, VehicleConfig
from sitl_mock.geometry import (
    LocalTangentPlane,
)


def test_in_process_simulator_with_pymavlink() -> None:
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavutil

    port, local, ctl = free_udp_block(1), free_udp_block(1), free_udp_block(1)
    sim = Simulator([VehicleConfig(instance=0, autopilot="ardupilot", target_port=port, local_port=local)],
                    SimConfig(control_port=ctl))
    with sim:
        conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=245)
        try:
            hb = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=5, condition="HEARTBEAT.type==2")
            assert hb is not None and hb.autopilot == 3 and hb.get_srcComponent() == 1
            conn.mav.command_long_send(1, 1, 511, 0, 30, 20_000, 0, 0, 0, 0, 0)  # ATTITUDE at 50 Hz
            ack = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=3)
            assert ack is not None and ack.result == 0
            t0, n = time.monotonic(), 0
            while time.monotonic() - t0 < 1.0:
                if conn.recv_match(type="ATTITUDE", blocking=True, timeout=0.2) is not None:
                    n += 1
            assert n >= 35  # ~50 Hz (the tick is 50 Hz)
            conn.mav.command_long_send(1, 1, 512, 0, 148, 0, 0, 0, 0, 0, 0)
            av = conn.recv_match(type="AUTOPILOT_VERSION", blocking=True, timeout=3)
            assert av is not None and av.capabilities & 8192
            conn.mav.command_long_send(1, 1, 31337, 0, 0, 0, 0, 0, 0, 0, 0)
            ack = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=3,
                                  condition="COMMAND_ACK.command==31337")
            assert ack is not None and ack.result == 3  # UNSUPPORTED
            assert sim.truth(0)["mode"] == "STABILIZE"
        finally:
            conn.close()


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_every_message_builder_and_wind_noise(autopilot: str) -> None:
    """Every message the vehicle can send packs, with wind, noise, GPS loss and in flight."""
    from pymavlink.dialects.v20 import common as mavlink2

    from sitl_mock.messages import BUILDERS
    from sitl_mock.vehicle import Vehicle

    clock = [0.0]
    cfg = VehicleConfig(autopilot=autopilot, wind_ne_m_s=(3.0, -1.0), position_noise_m=0.5)  # type: ignore[arg-type]
    v = Vehicle(cfg, SimConfig(), lambda: clock[0], LocalTangentPlane(47.0, 8.0, 400.0))
    v.af.armed = True
    v.af.d, v.af.landed = -10.0, False
    enc = mavlink2.MAVLink(None, 1, 1)
    for gps_loss in (False, True):
        v.faults.gps_loss = gps_loss
        for _ in range(20):
            clock[0] += 0.02
            v.step(clock[0], 0.02)
        for mid, (builder, _) in BUILDERS.items():
            buf = builder(v).pack(enc)
            assert len(buf) > 10, mid
    assert v.truth()["vx"] != 0.0  # the wind pushed it a little
