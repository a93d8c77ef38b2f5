"""Velocity setpoints: type_mask, frame, validity, the streamer."""

from __future__ import annotations

import math

import pytest

from companion.vehicle.setpoints import (
    MAV_FRAME_LOCAL_NED,
    TYPE_MASK_VELOCITY_YAW,
    TYPE_MASK_VELOCITY_YAW_RATE,
    SetpointStreamer,
    VelocityCommand,
    ned_velocity_fields,
)


def test_type_masks_match_mavlink() -> None:
    assert TYPE_MASK_VELOCITY_YAW_RATE == 0x05C7 == 1479
    assert TYPE_MASK_VELOCITY_YAW == 0x09C7 == 2503


def test_enu_command_goes_out_as_ned() -> None:
    f = ned_velocity_fields(VelocityCommand(1.0, 2.0, 0.5, 0.1, issued_s=0.0, validity_s=1.0))
    assert f["coordinate_frame"] == MAV_FRAME_LOCAL_NED
    assert (f["vx"], f["vy"], f["vz"], f["yaw_rate"]) == (2.0, 1.0, -0.5, 0.1)
    assert f["type_mask"] == TYPE_MASK_VELOCITY_YAW_RATE


def test_stale_command_becomes_zero() -> None:
    cmd = VelocityCommand(1.0, 0.0, 0.0, 0.2, issued_s=10.0, validity_s=0.5)
    assert cmd.effective_at(10.4) is cmd
    assert cmd.effective_at(10.6).is_zero


def test_invalid_commands_refused() -> None:
    with pytest.raises(ValueError):
        VelocityCommand(math.nan, 0, 0, 0, 0.0, 1.0)
    with pytest.raises(ValueError):
        VelocityCommand(0, 0, 0, 0, 0.0, 0.0)
    with pytest.raises(ValueError):
        SetpointStreamer(lambda f: None, rate_hz=4.0)
    # a simulation at half speed: 3.5 Hz of wall time is 7 Hz of the vehicle's own clock
    SetpointStreamer(lambda f: None, rate_hz=3.5, time_scale=0.5)
    with pytest.raises(ValueError):
        SetpointStreamer(lambda f: None, rate_hz=3.5, time_scale=1.0)


def test_streamer_ticks_send_current_then_zero() -> None:
    now = [100.0]
    sent: list[dict[str, float | int]] = []
    extras: list[int] = []
    s = SetpointStreamer(sent.append, rate_hz=20.0, clock=lambda: now[0])
    s.add_extra(lambda: extras.append(1))
    s.set_velocity(0.0, 3.0, 0.0, 0.0, validity_s=0.5)
    s.tick()
    now[0] += 0.4
    s.tick()
    now[0] += 0.2  # 0.6 s old now
    s.tick()
    assert [f["vx"] for f in sent] == [3.0, 3.0, 0.0]
    assert len(extras) == 3
    assert s.max_gap_s == pytest.approx(0.4)


def test_streamer_survives_send_errors() -> None:
    calls = []

    def send(f: dict[str, float | int]) -> None:
        calls.append(f)
        raise OSError("network unreachable")

    s = SetpointStreamer(send)
    s.tick()
    s.tick()
    assert len(calls) == 2 and s.sent == 2


def test_streamer_thread_only_fills_in_when_the_caller_stops_sending() -> None:
    """A caller that sends faster than ``rate_hz`` (the companion's tick) never wakes the thread to send;
    once the caller stops, the thread keeps the stream at ``rate_hz``."""
    import threading
    import time

    sent_by: list[str] = []
    s = SetpointStreamer(lambda f: sent_by.append(threading.current_thread().name), rate_hz=5.0)
    s.start()
    try:
        s.set_velocity(1.0, 0.0, 0.0, 0.0, validity_s=5.0)
        for _ in range(20):  # 1 s of sends every 50 ms: the thread's 200 ms never runs out
            s.send_now()
            time.sleep(0.05)
        by_thread = sent_by.count("setpoint-streamer")
        assert by_thread <= 1, sent_by  # at most the one it sends as it starts
        assert s.max_gap_s < 0.2
        n = len(sent_by)
        time.sleep(1.0)  # the caller stops: the thread takes over at 5 Hz
        assert 3 <= sent_by[n:].count("setpoint-streamer") <= 7
    finally:
        s.stop()
    n = len(sent_by)
    s.send_now()  # stopped: nothing goes out
    assert len(sent_by) == n


def test_on_a_lossy_link_the_thread_also_fills_in_between_the_callers_sends() -> None:
    """``lossy`` (the link measured lost frames): after a third of a period without a send the thread
    sends, so a caller at 10 Hz with a 7 Hz streamer gets about twice the stream."""
    import threading
    import time

    sent_by: list[str] = []
    s = SetpointStreamer(lambda f: sent_by.append(threading.current_thread().name), rate_hz=7.0)
    s.start()
    try:
        s.set_velocity(1.0, 0.0, 0.0, 0.0, validity_s=5.0)
        for lossy in (False, True):
            s.lossy = lossy
            n = len(sent_by)
            for _ in range(15):  # 1.5 s of a 10 Hz caller
                s.send_now()
                time.sleep(0.1)
            by_thread = sent_by[n:].count("setpoint-streamer")
            if lossy:
                assert by_thread >= 10, by_thread  # about one between each two of the caller's
            else:
                assert by_thread <= 1, by_thread
    finally:
        s.stop()


def test_recent_max_gap_is_the_largest_since_it_was_last_taken() -> None:
    now = [0.0]
    s = SetpointStreamer(lambda f: None, rate_hz=20.0, clock=lambda: now[0])
    for t in (0.0, 0.1, 0.45, 0.5):  # gaps 0.1, 0.35, 0.05
        now[0] = t
        s.tick()
    assert s.take_recent_max_gap_s() == pytest.approx(0.35)
    assert s.take_recent_max_gap_s() == 0.0  # taken
    now[0] = 0.7
    s.tick()
    assert s.take_recent_max_gap_s() == pytest.approx(0.2)
    assert s.max_gap_s == pytest.approx(0.35)  # the run's largest stays
