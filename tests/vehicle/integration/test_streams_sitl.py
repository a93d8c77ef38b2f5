"""Telemetry rates against the real vehicle model, whose default stream tables are the stacks' own
(docs/sitl.md, "Fidelity: stream tables"; docs/vehicle.md, "Telemetry the companion asks for"): the
companion asks for every rate it depends on, checks what it gets, asks again when a stream falls short,
and on an instance shared with a ground station never turns a stream off or lowers it."""

from __future__ import annotations

import time

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from companion.sim.procs import free_udp_block
from tests.harness import open_link, start_vehicle_model, wait_until
from tests.sitl_mock.integration.mav import MavClient

DEPENDED_ON = {"GLOBAL_POSITION_INT": 10.0, "ATTITUDE": 10.0, "GIMBAL_DEVICE_ATTITUDE_STATUS": 10.0,
               "EXTENDED_SYS_STATE": 2.0}


def _rates(client: MavClient, seconds: float) -> dict[str, float]:
    """Messages a second of each type from component 1 arriving at ``client`` (bounded)."""
    counts: dict[str, int] = {}
    deadline = time.monotonic() + seconds
    for _ in range(200_000):
        left = deadline - time.monotonic()
        if left <= 0:
            break
        m = client.conn.recv_match(blocking=True, timeout=min(0.1, left))
        if m is not None and m.get_srcComponent() == 1:
            counts[m.get_type()] = counts.get(m.get_type(), 0) + 1
    return {k: n / seconds for k, n in counts.items()}


@pytest.mark.timeout(60)
@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_the_companion_gets_every_rate_it_depends_on(autopilot: str) -> None:
    """PX4's Onboard defaults give the gimbal read-back at 1 Hz, ArduPilot's none at all."""
    def as_asked(rates: dict[str, float]) -> bool:
        return all(abs(rates.get(name, 0.0) - hz) <= 0.3 * hz for name, hz in DEPENDED_ON.items())

    with start_vehicle_model(autopilot) as vm, open_link(vm) as link:
        # a whole 2 s window after the requests (the first holds the stack's own defaults)
        wait_until(lambda: as_asked(link.health().message_rates_hz), 8.0,
                   message=lambda: str(link.health().message_rates_hz))
        with vm.control() as ctl:  # off, not only dropped on arrival: the vehicle no longer sends it
            lpn = str(mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED)
            before = ctl.request("stats")["sent"][0].get(lpn, 0)
            time.sleep(1.0)
            assert ctl.request("stats")["sent"][0].get(lpn, 0) == before
        assert set(DEPENDED_ON) <= set(link.health().stream_rates_hz)  # and watched


@pytest.mark.timeout(90)
def test_ardupilot_stream_group_reset_by_a_ground_station_is_asked_for_again() -> None:
    """Behind mavlink-router a ground station's REQUEST_DATA_STREAM resets a whole group on the shared port
    (GCS_Param.cpp handle_request_data_stream): the companion sees the gimbal read-back fall short and asks
    for it again, within 5 s and a window."""
    gcs_port = free_udp_block(1)
    with start_vehicle_model("ardupilot", extra=["--gcs-port", str(gcs_port), "--gcs-shared"]) as vm:
        gcs = MavClient(gcs_port)
        try:
            gcs.wait_heartbeat()
            with open_link(vm) as link:
                wait_until(lambda: link.health().message_rates_hz.get("GIMBAL_DEVICE_ATTITUDE_STATUS", 0) > 7, 8.0)
                gcs.mav.request_data_stream_send(1, 1, mavlink2.MAV_DATA_STREAM_EXTRA3, 1, 1)  # EXTRA3 at 1 Hz
                wait_until(lambda: link.health().message_rates_hz.get("GIMBAL_DEVICE_ATTITUDE_STATUS", 10) < 3,
                           6.0, message="the ground station's request took effect")
                wait_until(lambda: link.health().stream_rerequests >= 1, 15.0)
                wait_until(lambda: link.health().message_rates_hz.get("GIMBAL_DEVICE_ATTITUDE_STATUS", 0) > 7, 8.0)
                assert link.health().stream_rerequests <= 3  # at most once per 5 s
        finally:
            gcs.close()


@pytest.mark.timeout(60)
def test_px4_shared_instance_streams_are_never_turned_off_or_lowered() -> None:
    """PX4 keeps one stream table per instance: what the companion sets there, the ground station behind
    the same router gets. On a shared instance it neither turns LOCAL_POSITION_NED off nor lowers
    GLOBAL_POSITION_INT from PX4's 50 Hz to its own 10."""
    gcs_port = free_udp_block(1)
    with start_vehicle_model("px4", extra=["--gcs-port", str(gcs_port), "--gcs-shared"]) as vm:
        gcs = MavClient(gcs_port)
        try:
            gcs.wait_heartbeat()
            with open_link(vm, shared_instance=True) as link:
                time.sleep(1.0)
                gcs.drain()
                seen = _rates(gcs, 2.0)
                assert seen.get("LOCAL_POSITION_NED", 0.0) > 20.0, seen
                assert seen.get("GLOBAL_POSITION_INT", 0.0) > 30.0, seen
                # what it needs and PX4 sends too slowly is raised, for both
                assert seen.get("GIMBAL_DEVICE_ATTITUDE_STATUS", 0.0) > 7.0, seen
                # and the companion gets PX4's 50 Hz (a whole 2 s window of it)
                wait_until(lambda: link.health().message_rates_hz.get("GLOBAL_POSITION_INT", 0.0) > 30.0, 5.0)
        finally:
            gcs.close()
