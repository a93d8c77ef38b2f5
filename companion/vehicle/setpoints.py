"""Velocity + yaw-rate setpoints and the setpoint streamer.

The controller calls ``SetpointStreamer.set_velocity(vx, vy, vz, yaw_rate, validity_s)`` in the swarm frame
(ENU, m/s; yaw rate clockwise rad/s = dψ^r/dt) whenever it has a new command, and may send it at once with
``send_now()`` (the companion's control tick does: the setpoint leaves the moment it is computed). The
streamer's own thread guarantees the stream: whenever ``1 / rate_hz`` passes with no setpoint sent, it sends
the current command, so a caller that sends at ``rate_hz`` or faster never wakes it to send, and a caller
that stops (a slow tick, a pause) leaves a ``rate_hz`` stream behind it. SET_POSITION_TARGET_LOCAL_NED goes
out in MAV_FRAME_LOCAL_NED; a command older than its validity is sent as zero velocity and zero yaw rate.
Other per-setpoint senders (the gimbal attitude) can ride along with ``add_extra``. ``max_gap_s`` is the
largest gap seen between two sends (docs/architecture.md "One control tick": target ≤ 0.2 s).
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

from companion.vehicle.frames import enu_to_ned

log = logging.getLogger(__name__)

MAV_FRAME_LOCAL_NED = 1

# POSITION_TARGET_TYPEMASK: the bits say what to IGNORE.
IGNORE_PX, IGNORE_PY, IGNORE_PZ = 1, 2, 4
IGNORE_VX, IGNORE_VY, IGNORE_VZ = 8, 16, 32
IGNORE_AX, IGNORE_AY, IGNORE_AZ = 64, 128, 256
FORCE_SET = 512
IGNORE_YAW, IGNORE_YAW_RATE = 1024, 2048

#: velocity + yaw rate (positions, accelerations and yaw angle ignored) = 0x05C7 = 1479.
TYPE_MASK_VELOCITY_YAW_RATE = IGNORE_PX | IGNORE_PY | IGNORE_PZ | IGNORE_AX | IGNORE_AY | IGNORE_AZ | IGNORE_YAW
#: velocity + yaw angle = 0x09C7 = 2503.
TYPE_MASK_VELOCITY_YAW = IGNORE_PX | IGNORE_PY | IGNORE_PZ | IGNORE_AX | IGNORE_AY | IGNORE_AZ | IGNORE_YAW_RATE

#: the slowest guaranteed stream: a 0.2 s gap at most (docs/architecture.md, "One control tick"; PX4 needs
#: > 2 Hz, ArduPilot's GUID_TIMEOUT is 3 s)
MIN_RATE_HZ = 5.0
#: on a lossy link the thread fills in after 1/LOSSY_FILL_IN of a period (7 Hz -> 21 Hz): with 20 % of
#: frames lost, a 0.5 s gap then takes ten losses in a row (1e-7), not four (2e-3)
LOSSY_FILL_IN = 3.0


@dataclass(frozen=True)
class VelocityCommand:
    """A velocity command in the swarm frame (ENU m/s, yaw rate rad/s clockwise), valid for ``validity_s``
    after ``issued_s`` (``time.monotonic()``)."""

    vx_m_s: float
    vy_m_s: float
    vz_m_s: float
    yaw_rate_rad_s: float
    issued_s: float
    validity_s: float

    def __post_init__(self) -> None:
        for name in ("vx_m_s", "vy_m_s", "vz_m_s", "yaw_rate_rad_s"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"velocity command {name} must be finite")
        if not self.validity_s > 0:  # also refuses NaN
            raise ValueError("validity_s must be positive")

    def effective_at(self, now_s: float) -> VelocityCommand:
        """Itself while valid, a zero-velocity command once older than its validity."""
        if now_s - self.issued_s <= self.validity_s:
            return self
        return ZERO_COMMAND

    @property
    def is_zero(self) -> bool:
        """All components zero."""
        return self.vx_m_s == 0 and self.vy_m_s == 0 and self.vz_m_s == 0 and self.yaw_rate_rad_s == 0


ZERO_COMMAND = VelocityCommand(0.0, 0.0, 0.0, 0.0, issued_s=-math.inf, validity_s=math.inf)


def ned_velocity_fields(cmd: VelocityCommand) -> dict[str, float | int]:
    """The SET_POSITION_TARGET_LOCAL_NED fields for a velocity + yaw-rate command."""
    vn, ve, vd = enu_to_ned(cmd.vx_m_s, cmd.vy_m_s, cmd.vz_m_s)
    return {
        "coordinate_frame": MAV_FRAME_LOCAL_NED,
        "type_mask": TYPE_MASK_VELOCITY_YAW_RATE,
        "x": 0.0,
        "y": 0.0,
        "z": 0.0,
        "vx": vn,
        "vy": ve,
        "vz": vd,
        "afx": 0.0,
        "afy": 0.0,
        "afz": 0.0,
        "yaw": 0.0,
        "yaw_rate": cmd.yaw_rate_rad_s,
    }


SendVelocity = Callable[[dict[str, float | int]], None]


class SetpointStreamer:
    """Keeps a setpoint going out at least every ``1 / rate_hz`` (see the module docstring).

    ``send(fields)`` sends one SET_POSITION_TARGET_LOCAL_NED with the given fields (the link provides it).
    Thread-safe: ``set_velocity`` and ``send_now`` may be called from any thread or the event loop.
    """

    def __init__(self, send: SendVelocity, rate_hz: float = 20.0, clock: Callable[[], float] = time.monotonic,
                 time_scale: float = 1.0):
        # the vehicle's own timeouts run on its clock: in a simulation at time_scale K, rate_hz wall = rate / K
        if not rate_hz / time_scale >= MIN_RATE_HZ:
            raise ValueError(f"setpoint rate must be >= {MIN_RATE_HZ} Hz of the vehicle's time "
                             "(PX4 offboard / ArduPilot guided)")
        self._send = send
        self.period_s = 1.0 / rate_hz
        self._clock = clock
        self._lock = threading.Lock()
        self._send_lock = threading.Lock()  # one send at a time: the caller's and the thread's
        self._cmd: VelocityCommand = ZERO_COMMAND
        self._extras: list[Callable[[], None]] = []
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.sent = 0
        #: the link loses frames (the link sets it): the thread then also fills in after a third of a
        #: period, between the caller's sends, so that a run of lost setpoints seldom becomes a gap
        self.lossy = False
        self.max_gap_s = 0.0
        self._recent_max_gap_s = 0.0  # since the last take_recent_max_gap_s()
        self._last_send_s: float | None = None
        self.last_sent: VelocityCommand = ZERO_COMMAND

    def set_velocity(
        self, vx_m_s: float, vy_m_s: float, vz_m_s: float, yaw_rate_rad_s: float, validity_s: float = 0.5
    ) -> None:
        """New command (swarm ENU, m/s; yaw rate rad/s clockwise), valid for ``validity_s`` from now."""
        cmd = VelocityCommand(vx_m_s, vy_m_s, vz_m_s, yaw_rate_rad_s, self._clock(), validity_s)
        with self._lock:
            self._cmd = cmd

    def stop_moving(self) -> None:
        """Zero velocity from now on (until the next ``set_velocity``)."""
        with self._lock:
            self._cmd = ZERO_COMMAND

    def add_extra(self, fn: Callable[[], None]) -> None:
        """Call ``fn()`` on every tick after the velocity setpoint (e.g. the gimbal attitude stream)."""
        with self._lock:
            self._extras.append(fn)

    def remove_extra(self, fn: Callable[[], None]) -> None:
        """Stop calling ``fn`` on each tick."""
        with self._lock:
            if fn in self._extras:
                self._extras.remove(fn)

    def take_recent_max_gap_s(self) -> float:
        """The largest gap between two sends since the last call (s; 0 if none), for the tick-rate governor."""
        with self._lock:
            gap, self._recent_max_gap_s = self._recent_max_gap_s, 0.0
        return gap

    @property
    def running(self) -> bool:
        """The thread is sending."""
        return self._thread is not None and self._thread.is_alive()

    def start(self) -> None:
        """Start streaming (idempotent)."""
        if self.running:
            return
        self._stop = threading.Event()  # its own: a thread stopped without waiting may still be ending
        self._last_send_s = None
        self.max_gap_s = 0.0
        self._thread = threading.Thread(target=self._run, args=(self._stop,), name="setpoint-streamer", daemon=True)
        self._thread.start()

    def stop(self, wait: bool = True) -> None:
        """Stop streaming; ``wait``: until the thread has ended (it ends within one send either way)."""
        self._stop.set()
        if wait and self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)
        self._thread = None

    def send_now(self) -> None:
        """Send the current command (and the extras) now, from the caller's thread; the thread's next send
        moves to one period from now. Only while streaming: a stopped streamer sends nothing."""
        if self.running:
            self.tick()

    def tick(self) -> None:
        """Send one setpoint now (the thread and ``send_now`` call this; tests may too)."""
        with self._send_lock:
            now = self._clock()
            with self._lock:
                cmd = self._cmd.effective_at(now)
                extras = list(self._extras)
            try:
                self._send(ned_velocity_fields(cmd))
            except OSError as exc:  # a send error must not kill the stream
                log.warning("setpoint send failed: %s", exc)
            self.last_sent = cmd
            self.sent += 1
            if self._last_send_s is not None:
                gap = now - self._last_send_s
                self.max_gap_s = max(self.max_gap_s, gap)
                with self._lock:  # take_recent_max_gap_s swaps it under this lock
                    self._recent_max_gap_s = max(self._recent_max_gap_s, gap)
            self._last_send_s = now
            for fn in extras:
                try:
                    fn()
                except Exception:  # one broken extra must not stop the velocity stream
                    log.exception("extra setpoint sender failed")

    def _run(self, stop: threading.Event) -> None:
        self.tick()
        while not stop.is_set():
            period = self.period_s / LOSSY_FILL_IN if self.lossy else self.period_s
            last = self._last_send_s
            due_in = period if last is None else last + period - self._clock()
            if due_in <= 0:  # nobody sent for a period: we do
                self.tick()
                due_in = period
            stop.wait(due_in)
