"""The stream-rate watch (``companion.vehicle.stream_check``), on a virtual clock."""

from __future__ import annotations

import itertools

import pytest

from companion.vehicle.stream_check import StreamWatch


class Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def feed(w: StreamWatch, clock: Clock, name: str, rate_hz: float, seconds: float, keep: float = 1.0) -> None:
    """Frames of ``name`` at ``rate_hz`` for ``seconds``, of which ``keep`` arrive (evenly)."""
    n = round(rate_hz * seconds)
    kept = 0.0
    for _ in range(n):
        clock.t += 1.0 / rate_hz
        kept += keep
        if kept >= 1.0:
            kept -= 1.0
            w.count(name)


def test_a_stream_at_its_rate_is_not_asked_for_again_and_its_rate_is_measured() -> None:
    clock = Clock()
    w = StreamWatch(clock=clock)
    w.requested("GLOBAL_POSITION_INT", 10.0)
    feed(w, clock, "GLOBAL_POSITION_INT", 10.0, 2.05)
    assert w.due(0.0) == []
    assert w.measured_hz()["GLOBAL_POSITION_INT"] == pytest.approx(10.0, rel=0.05)


def test_frame_loss_is_not_a_short_stream() -> None:
    """20 % of every frame lost (sequence gaps): the stream itself is at its rate."""
    clock = Clock()
    w = StreamWatch(clock=clock)
    w.requested("ATTITUDE", 10.0)
    feed(w, clock, "ATTITUDE", 10.0, 2.05, keep=0.8)
    assert w.due(0.2) == []
    feed(w, clock, "ATTITUDE", 10.0, 2.05, keep=0.6)
    clock.t += 5.0
    assert w.due(0.2) == ["ATTITUDE"]  # 6 Hz of what arrives at 20 % loss: 7.5 Hz sent, short of 7


def test_a_short_stream_is_asked_for_again_at_most_once_per_5_s() -> None:
    clock = Clock()
    w = StreamWatch(clock=clock)
    w.requested("GIMBAL_DEVICE_ATTITUDE_STATUS", 10.0)
    asked = []
    for _ in range(40):  # 20 s of a stream reset to 2 Hz (a ground station's REQUEST_DATA_STREAM)
        feed(w, clock, "GIMBAL_DEVICE_ATTITUDE_STATUS", 2.0, 0.5)
        asked += [(round(clock.t, 1), n) for n in w.due(0.0)]
    times = [t for t, _ in asked]
    assert len(asked) >= 3 and all(b - a >= 5.0 for a, b in itertools.pairwise(times))
    assert w.rerequests == len(asked)
    assert w.measured_hz()["GIMBAL_DEVICE_ATTITUDE_STATUS"] == pytest.approx(2.0, rel=0.1)


def test_a_slow_stream_is_judged_over_a_window_that_holds_a_few_frames() -> None:
    clock = Clock()
    w = StreamWatch(clock=clock)
    w.requested("HOME_POSITION", 0.5)
    feed(w, clock, "HOME_POSITION", 0.5, 4.0)  # 2 frames in 4 s: its window is 8 s
    assert w.due(0.0) == [] and "HOME_POSITION" not in w.measured_hz()
    feed(w, clock, "HOME_POSITION", 0.5, 4.1)
    assert w.due(0.0) == [] and w.measured_hz()["HOME_POSITION"] == pytest.approx(0.5, rel=0.1)


def test_streams_turned_off_are_not_watched_and_a_new_request_restarts_the_window() -> None:
    clock = Clock()
    w = StreamWatch(clock=clock)
    w.requested("LOCAL_POSITION_NED", 0.0)
    assert "LOCAL_POSITION_NED" not in w.watched()
    w.requested("SYS_STATUS", 1.0)
    clock.t += 10.0  # nothing came for 10 s ...
    w.requested("SYS_STATUS", 1.0)  # ... but it was just asked for again: a whole window to show
    assert w.due(0.0) == []
    clock.t += 4.1
    assert w.due(0.0) == []  # its window (4 s) is over and empty, but it was asked for 4.1 s ago
    clock.t += 4.0
    assert w.due(0.0) == ["SYS_STATUS"]
