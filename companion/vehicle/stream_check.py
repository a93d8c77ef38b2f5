"""Is each telemetry stream the companion asked for arriving at the rate it asked for?

The companion depends on rates it sets with SET_MESSAGE_INTERVAL, and the autopilot may not keep them: a
ground station on a shared ArduPilot port resets a whole stream group with REQUEST_DATA_STREAM, a
reboot or a router drops them, a PX4 instance may have been set by someone else (docs/vehicle.md). So each
stream is counted over a window of at least ``min_window_s`` (longer for slow ones, so that a window
holds a few frames), corrected for the frames the link is losing anyway, and one that arrives at less
than ``min_share`` of its rate is asked for again, at most once per ``rerequest_every_s``.

Pure: the link feeds it frames and the time; it says which to ask for again.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass

#: a window holds at least this many frames of a stream at its rate
FRAMES_PER_WINDOW = 4


@dataclass
class _Stream:
    rate_hz: float  # wall Hz asked for
    window_s: float
    start_s: float  # of the current window
    count: int = 0
    requested_s: float = 0.0  # when it was last asked for
    measured_hz: float | None = None  # over the last whole window, corrected for loss


class StreamWatch:
    """Counts the streams asked for and names those to ask for again."""

    def __init__(self, min_share: float = 0.7, min_window_s: float = 2.0, rerequest_every_s: float = 5.0,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.min_share = min_share
        self.min_window_s = min_window_s
        self.rerequest_every_s = rerequest_every_s
        self._clock = clock
        self._streams: dict[str, _Stream] = {}
        self.rerequests = 0  # streams asked for again

    def requested(self, name: str, rate_hz: float) -> None:
        """``name`` was asked for at ``rate_hz`` (wall Hz; <= 0: off, not watched). Restarts its window, so
        the answer has a whole window to show."""
        if rate_hz <= 0:
            self._streams.pop(name, None)
            return
        now = self._clock()
        window = max(self.min_window_s, FRAMES_PER_WINDOW / rate_hz)
        self._streams[name] = _Stream(rate_hz, window, now, requested_s=now)

    def watched(self) -> frozenset[str]:
        return frozenset(self._streams)

    def count(self, name: str) -> None:
        """One frame of ``name`` arrived (cheap: call for every frame)."""
        s = self._streams.get(name)
        if s is not None:
            s.count += 1

    def measured_hz(self) -> dict[str, float]:
        """Each watched stream's rate over its last whole window (loss-corrected; absent before one)."""
        return {n: s.measured_hz for n, s in self._streams.items() if s.measured_hz is not None}

    def due(self, loss_fraction: float) -> list[str]:
        """Close the windows that are over; the streams short of their rate that may be asked for again
        now (each then counts as asked for: call ``requested`` again when it is)."""
        now = self._clock()
        keep = max(0.0, 1.0 - min(loss_fraction, 0.9))  # the share of frames that arrive at all
        out: list[str] = []
        for name, s in self._streams.items():
            elapsed = now - s.start_s
            if elapsed < s.window_s:
                continue
            s.measured_hz = s.count / elapsed / keep
            s.count, s.start_s = 0, now
            if s.measured_hz < self.min_share * s.rate_hz and now - s.requested_s >= self.rerequest_every_s:
                s.requested_s = now  # at most once per rerequest_every_s, whether or not the request works
                out.append(name)
                self.rerequests += 1
        return out

    def forget(self, names: Iterable[str]) -> None:
        for name in names:
            self._streams.pop(name, None)
