"""One MAVLink-over-UDP link of a vehicle: non-blocking socket, faults, signing, reply address."""

from __future__ import annotations

import asyncio
import random
import time
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2

from .faults import Faults


def new_signing_timestamp() -> int:
    """MAVLink 2 signing timestamp now: units of 10 us since 2015-01-01 00:00 UTC."""
    return int((time.time() - 1420070400.0) * 100_000)


class Link(asyncio.DatagramProtocol):
    """Sends to the address that last sent a valid (and, with signing, correctly signed) frame."""

    def __init__(self, name: str, default_remote: tuple[str, int], faults: Faults, rng: random.Random,
                 now: Callable[[], float], on_message: Callable[[Any, Link], None],
                 signing_key: bytes | None, accepts_unsigned: Callable[[int], bool] | None = None,
                 mirror: tuple[str, int] | None = None) -> None:
        self.name = name
        self.remote = default_remote
        #: a second client of this same instance (a ground station behind mavlink-router): it gets every
        #: frame too, and what it sends is handled on this link, sharing its stream table
        self.mirror = mirror
        self.faults = faults
        self.rng = rng
        self.now = now
        self.on_message = on_message
        self.transport: asyncio.DatagramTransport | None = None
        self.parser = mavlink2.MAVLink(None)
        self.parser.robust_parsing = True
        if signing_key is not None:  # None: no signing at all, a signed frame is taken unchecked (as MAVLink's C
            # library with mavlink_status_t.signing == NULL)
            self.parser.signing.secret_key = signing_key
            self.parser.signing.timestamp = new_signing_timestamp()
            if accepts_unsigned is not None:  # the ids the stack takes unsigned (or wrongly signed) all the same
                self.parser.signing.allow_unsigned_callback = lambda _mav, msgid: accepts_unsigned(msgid)
        self.signing = signing_key is not None
        self.rx_frames = 0
        self.rx_dropped = 0
        self.rx_bad = 0
        self.rx_unsigned_rejected = 0
        self.rx_badsig_rejected = 0
        self.tx_frames = 0
        self.tx_dropped = 0
        self.last_rx_time = -1.0  # sim time of the last valid frame
        self._loop: asyncio.AbstractEventLoop | None = None

    # ---- asyncio protocol -----------------------------------------------------------------------
    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = transport  # type: ignore[assignment]
        self._loop = asyncio.get_running_loop()

    def error_received(self, exc: Exception) -> None:  # ICMP port unreachable etc.: ignore
        pass

    def _blocked(self) -> bool:
        f = self.faults
        if f.blackout_until > 0.0 and self.now() < f.blackout_until:
            return True
        return f.loss_pct > 0.0 and self.rng.random() * 100.0 < f.loss_pct

    def _delay_s(self) -> float:
        f = self.faults
        if f.latency_ms <= 0.0 and f.jitter_ms <= 0.0:
            return 0.0
        return (f.latency_ms + self.rng.random() * f.jitter_ms) / 1000.0

    def datagram_received(self, data: bytes, addr: tuple[str | Any, int]) -> None:
        if self._blocked():
            self.rx_dropped += 1
            return
        delay = self._delay_s()
        if delay > 0.0 and self._loop is not None:
            self._loop.call_later(delay, self._process, data, addr)
        else:
            self._process(data, addr)

    def _process(self, data: bytes, addr: tuple[str | Any, int]) -> None:
        try:
            msgs = self.parser.parse_buffer(data)
        except Exception:  # pymavlink raises on some malformed input even in robust mode
            self.rx_bad += 1
            return
        if not msgs:
            return
        for m in msgs:
            if m.get_type() == "BAD_DATA":
                reason = str(getattr(m, "reason", ""))
                if "signature" in reason:
                    signed = len(data) > 2 and data[0] == 0xFD and bool(data[2] & 0x01)
                    if signed:
                        self.rx_badsig_rejected += 1
                    else:
                        self.rx_unsigned_rejected += 1
                else:
                    self.rx_bad += 1
                continue
            self.rx_frames += 1
            if (addr[0], addr[1]) != self.mirror:
                self.remote = (addr[0], addr[1])
            self.last_rx_time = self.now()
            self.on_message(m, self)

    # ---- sending --------------------------------------------------------------------------------
    def send(self, buf: bytes) -> None:
        if self.transport is None:
            return
        if self._blocked():
            self.tx_dropped += 1
            return
        self.tx_frames += 1
        delay = self._delay_s()
        for addr in (self.remote,) if self.mirror is None or self.mirror == self.remote else (self.remote,
                                                                                               self.mirror):
            if delay > 0.0 and self._loop is not None:
                self._loop.call_later(delay, self._sendto, buf, addr)
            else:
                self.transport.sendto(buf, addr)

    def _sendto(self, buf: bytes, addr: tuple[str, int]) -> None:
        if self.transport is not None and not self.transport.is_closing():
            self.transport.sendto(buf, addr)

    def stats(self) -> dict[str, object]:
        return {
            "remote": f"{self.remote[0]}:{self.remote[1]}",
            "mirror": f"{self.mirror[0]}:{self.mirror[1]}" if self.mirror else None,
            "signing": self.signing,
            "rx_frames": self.rx_frames,
            "rx_dropped": self.rx_dropped,
            "rx_bad": self.rx_bad,
            "rx_unsigned_rejected": self.rx_unsigned_rejected,
            "rx_badsig_rejected": self.rx_badsig_rejected,
            "tx_frames": self.tx_frames,
            "tx_dropped": self.tx_dropped,
        }
