"""The one reader of a vehicle link: a thread that owns the transport's receiving side.

Every frame the link receives is read and decoded here, on the ``mavlink-rx`` thread, and handed to the
link's ``on_message``; nothing else reads the socket. ``after_read()`` runs after each wake-up (the link's
connection check). When it reads:

* **as frames come**, until a control loop first calls ``settle()`` (a link used on its own), and while
  ``eager()`` says someone needs each frame at once: an answer is awaited (COMMAND_ACK, PARAM_VALUE...), the
  autopilot is not yet found, or a loop waits for a position to tick on;
* **just before the next tick** once a loop settles every ``tick_period_s``: ``PREFETCH_LEAD_S`` before one
  period after the last ``settle()``, so datagrams wait in the socket between ticks and are read in one
  wake-up per tick, and the tick's own ``settle()`` finds them handled;
* **as a backstop**, ``backstop_s`` after the last read when nothing else woke it.

``settle()`` makes sure what is queued has been handled before the tick reads the state: at once when
nothing is queued and no read is under way (the usual case, thanks to the read just before the tick),
else by waking the receiver and waiting until a read begun after the request has finished. Reading only
on the tick's request cost a thread hand-over on every tick (+3 ms of telemetry-to-setpoint latency at 4
drones); reading every frame as it comes, a wake-up per datagram (+25 % companion CPU): docs/benchmarks.md.

A datagram that is exactly one frame of a dropped message id is discarded unparsed (``drop_ids``; a peek
costs ~1 µs, a decode ~20 µs), its sequence number still reported through ``on_drop`` for the loss count.
"""

from __future__ import annotations

import contextlib
import logging
import os
import select
import sys
import threading
import time
from collections.abc import Callable
from typing import Any

from companion.vehicle.transport import Address, Chunk, Transport

log = logging.getLogger(__name__)

#: frames read in one go at most, so that a flood cannot hold the thread (the rest waits for the next turn)
MAX_CHUNKS_PER_READ = 1000
#: a descriptor that is readable this many times in a row with nothing to read is broken: poll instead
IDLE_WAKES_BROKEN = 1000
#: the read before a tick comes this long before it (s): the tick's wake-up may come early by a little
PREFETCH_LEAD_S = 0.003


class Receiver:
    """Reads ``transport``, decodes with ``codec`` (a pymavlink ``MAVLink``) and calls
    ``on_message(msg, rx_realtime_s)`` for every valid message, ``on_drop(system, component, seq)`` for a
    frame dropped unparsed, ``on_rejected(frame, address)`` for a frame refused by signing (its bytes, never
    decoded into the state: for the link's diagnosis of an unsigned autopilot) and ``after_read()`` after
    each turn. See the module docstring."""

    def __init__(
        self,
        transport: Transport,
        codec: Any,
        on_message: Callable[[Any, float | None], None],
        on_drop: Callable[[int, int, int], None],
        after_read: Callable[[], None],
        backstop_s: float,
        eager: Callable[[], bool] = lambda: False,
        on_rejected: Callable[[bytes, Address | None], None] | None = None,
    ) -> None:
        self._transport = transport
        self._on_rejected = on_rejected
        self._codec = codec
        self._on_message = on_message
        self._on_drop = on_drop
        self._after_read = after_read
        self._eager = eager
        #: the control loop's period (wall s), for the read just before each tick; None: no such read
        self.tick_period_s: float | None = None
        self._settled_s: float | None = None  # time.monotonic() of the last settle()
        self.backstop_s = backstop_s
        self.drop_ids: set[int] = set()
        self.dropped = 0  # frames dropped unparsed
        self.undecodable = 0  # chunks pymavlink raised on
        self.signature_rejected = 0  # frames refused by signing: unsigned, or a bad signature
        self._stop = threading.Event()
        self._wake_r, self._wake_w = os.pipe()
        self._wake_lock = threading.Lock()  # a wake-up never writes to a closed (or reused) descriptor
        os.set_blocking(self._wake_r, False)
        os.set_blocking(self._wake_w, False)
        self._cv = threading.Condition()
        self._started = 0  # reads begun ...
        self._finished = 0  # ... and done (settle waits for one begun after its request)
        self._last_read_s = -float("inf")
        self._thread: threading.Thread | None = None

    # ---- life cycle ---------------------------------------------------------------------------------
    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="mavlink-rx", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stop the thread and wait for it (the transport stays open: its owner closes it)."""
        self._stop.set()
        self.wake()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)
        self._thread = None
        with self._cv:
            self._cv.notify_all()
        with self._wake_lock:
            for fd in (self._wake_r, self._wake_w):
                with contextlib.suppress(OSError):
                    os.close(fd)
            self._wake_r = self._wake_w = -1

    # ---- requests from other threads ----------------------------------------------------------------
    def wake(self) -> None:
        """Have the thread read now."""
        with self._wake_lock, contextlib.suppress(OSError):  # full: a wake-up is pending anyway
            if self._wake_w >= 0:
                os.write(self._wake_w, b"\0")

    @property
    def last_read_s(self) -> float:
        """``time.monotonic()`` when the last read of the socket ended (-inf before the first)."""
        return self._last_read_s

    def settle(self, timeout_s: float = 0.05) -> bool:
        """Wait until everything queued now has been handled (True), or ``timeout_s`` wall s (False)."""
        thread = self._thread
        if thread is None or thread is threading.current_thread() or not thread.is_alive():
            return False
        first = self._settled_s is None
        self._settled_s = time.monotonic()
        with self._cv:
            want = self._started + 1
            idle = self._started == self._finished
        if idle and not self._queued():  # all handled already
            if first:
                self.wake()  # reads wait for the ticks from now on: the thread must know before its next wait
            return True
        self.wake()
        with self._cv:
            return self._cv.wait_for(lambda: self._finished >= want or self._stop.is_set(), timeout_s)

    def _queued(self) -> bool:
        """Something waits in the transport now (a readiness check only: nothing is read here)."""
        fd = self._transport.fileno()
        if fd < 0:
            return False
        probe = select.poll()
        probe.register(fd, select.POLLIN)
        try:
            return bool(probe.poll(0))
        except OSError:
            return False

    # ---- the thread ---------------------------------------------------------------------------------
    def _run(self) -> None:
        poller = select.poll()  # poll, not select: no limit on the descriptor's number
        poller.register(self._wake_r, select.POLLIN)
        watched = -1  # the transport descriptor registered now (-1: none)
        watch_fd = True
        idle_wakes = 0
        while not self._stop.is_set():
            settled = self._settled_s
            eager = settled is None or self._eager()
            want = self._transport.fileno() if watch_fd and eager else -1
            if want != watched:  # frames wanted as they come or not, a new descriptor (TCP reconnected)
                if watched >= 0:
                    with contextlib.suppress(KeyError, OSError):
                        poller.unregister(watched)
                if want >= 0:
                    poller.register(want, select.POLLIN)
                watched = want
            deadline = self._last_read_s + self.backstop_s
            period = self.tick_period_s
            if settled is not None and period:  # just before the next tick, not yet read for
                ahead = settled + period - PREFETCH_LEAD_S
                if ahead <= self._last_read_s:
                    ahead += period * (1 + int((self._last_read_s - ahead) // period))
                deadline = min(deadline, ahead)
            wait_s = max(0.0, deadline - time.monotonic())
            try:
                events = poller.poll(wait_s * 1000.0)
            except OSError:  # interrupted, or a descriptor closed under us: read what there is, go on
                events = []
            if self._stop.is_set():
                return
            woken = readable = False
            for ready_fd, _ in events:
                woken |= ready_fd == self._wake_r
                readable |= ready_fd == watched
            if woken:
                with contextlib.suppress(OSError):
                    os.read(self._wake_r, 4096)
            got = self._read()
            if readable and not woken and got == 0:
                idle_wakes += 1
                if idle_wakes >= IDLE_WAKES_BROKEN:
                    watch_fd = False
                    log.warning("MAVLink descriptor keeps waking with nothing to read: reading every %.3g s",
                                self.backstop_s)
            else:
                idle_wakes = 0
            try:
                self._after_read()
            except Exception:
                log.exception("after-read step failed")

    def _read(self) -> int:
        """Handle every chunk queued now (bounded); how many were read."""
        with self._cv:
            self._started += 1
            turn = self._started
        n = 0
        try:
            for _ in range(MAX_CHUNKS_PER_READ):
                try:
                    chunk = self._transport.read()
                except OSError as exc:  # a closed or failed socket must not kill the thread
                    log.debug("read failed: %s", exc)
                    break
                except Exception:  # nor anything else: this is the link's only reader
                    log.exception("transport read failed")
                    break
                if chunk is None:
                    break
                n += 1
                try:
                    self._decode(chunk)
                except Exception:  # a failing handler loses this chunk, not the link
                    log.exception("handling a received chunk failed")
        finally:
            self._last_read_s = time.monotonic()
            with self._cv:
                self._finished = turn
                self._cv.notify_all()
        return n

    def _decode(self, chunk: Chunk) -> None:
        data = chunk.data
        if self.drop_ids and self._transport.datagrams:
            frame = single_frame(data)
            if frame is not None and frame[0] in self.drop_ids:
                self.dropped += 1
                self._on_drop(frame[1], frame[2], frame[3])
                return
        codec = self._codec
        try:
            msgs = codec.parse_buffer(data)
        except Exception as exc:  # pymavlink raises on some malformed input even when parsing robustly
            self.undecodable += 1
            log.debug("undecodable input: %s", exc)
            msgs = None
        if self._transport.datagrams and codec.buf_len() > 0:
            reset_parser(codec)  # a datagram never continues in the next: a truncated one must not eat it
            self.undecodable += 1
        valid = False
        for msg in msgs or ():
            if msg.get_type() == "BAD_DATA":  # bad CRC, bad or missing signature: not from a peer we trust
                if "signature" in str(getattr(msg, "reason", "")):
                    self.signature_rejected += 1
                    if self._on_rejected is not None:
                        self._on_rejected(bytes(msg.data), chunk.address)
                continue
            valid = True
            self._on_message(msg, chunk.rx_realtime_s)
        if valid:
            self._transport.confirm_peer(chunk.address)


def reset_parser(codec: Any) -> None:
    """Forget a partial frame: pymavlink's parser as its ``MAVLink.__init__`` leaves it (no public call does
    this; tests/vehicle/test_pymavlink_seam.py holds it against the installed pymavlink)."""
    codec.buf = bytearray()
    codec.buf_index = 0
    codec.expected_length = sys.modules[type(codec).__module__].HEADER_LEN_V1 + 2
    codec.have_prefix_error = False


def single_frame(data: bytes) -> tuple[int, int, int, int] | None:
    """(message id, system id, component id, sequence number) of a datagram that is exactly one MAVLink 2
    (0xFD) or 1 (0xFE) frame, else None."""
    n = len(data)
    if n >= 12 and data[0] == 0xFD:
        signed = 13 if data[2] & 0x01 else 0
        if n == 12 + data[1] + signed:
            return data[7] | (data[8] << 8) | (data[9] << 16), data[5], data[6], data[4]
    elif n >= 8 and data[0] == 0xFE and n == 8 + data[1]:
        return data[5], data[3], data[4], data[2]
    return None
