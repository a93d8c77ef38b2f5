"""Kernel receive timestamps: when a telemetry datagram reached the socket, not when the companion read it.

The control loop ticks on a fixed grid and drains the socket once per tick, so the newest position may have
waited there for up to a period. Linux stamps each datagram on arrival once ``SO_TIMESTAMPNS`` is set on the
socket (socket(7)), and ``recvmsg`` hands the stamp over as ancillary data at the cost of a few hundred ns.
With it the loop can place its grid just after the position arrives (``companion.node.loop``, phase lock)
and the companion can measure telemetry-to-setpoint latency from the socket, as the benchmarks do.

Python's ``socket`` module does not name ``SO_TIMESTAMPNS``. Its value is 35 on the asm-generic ABI, which
covers the machines a companion runs on (x86, ARM, RISC-V); on other machines ``enable`` returns False and
nothing is stamped. Stamps are on ``CLOCK_REALTIME``; ``to_monotonic`` moves one onto ``time.monotonic``
right away, so a later step of the wall clock cannot skew it.
"""

from __future__ import annotations

import platform
import socket
import struct
import sys
import time
from typing import Any

SO_TIMESTAMPNS = 35  # = SCM_TIMESTAMPNS, include/uapi/asm-generic/socket.h (SO_TIMESTAMPNS_OLD)
#: machines whose Linux ABI takes the asm-generic socket option numbers
GENERIC_ABI_MACHINES = frozenset({"x86_64", "amd64", "i386", "i686", "aarch64", "arm64", "armv6l", "armv7l",
                                  "armv8l", "riscv64"})
_TIMESPEC = struct.Struct("@ll")  # the old ABI's struct timespec: two native longs (also on 32-bit ARM)
_ANCILLARY_BYTES = socket.CMSG_SPACE(_TIMESPEC.size)


def enable(sock: socket.socket) -> bool:
    """Ask the kernel to stamp every datagram ``sock`` receives; False where that is not available."""
    if not sys.platform.startswith("linux") or platform.machine().lower() not in GENERIC_ABI_MACHINES:
        return False
    if not hasattr(sock, "recvmsg"):
        return False
    try:
        sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
    except OSError:
        return False
    return True


def recv_stamped(sock: socket.socket, bufsize: int) -> tuple[bytes, Any, float | None]:
    """One datagram, its sender's address, and its arrival time (``CLOCK_REALTIME`` s; None if unstamped).
    Raises what ``recvfrom`` raises."""
    data, ancillary, _flags, address = sock.recvmsg(bufsize, _ANCILLARY_BYTES)
    for level, kind, payload in ancillary:
        if level == socket.SOL_SOCKET and kind == SO_TIMESTAMPNS and len(payload) >= _TIMESPEC.size:
            seconds, nanoseconds = _TIMESPEC.unpack_from(payload)
            return data, address, seconds + nanoseconds * 1e-9
    return data, address, None


def to_monotonic(realtime_s: float) -> float:
    """A ``CLOCK_REALTIME`` stamp taken moments ago, as ``time.monotonic()`` seconds."""
    return time.monotonic() - (time.time() - realtime_s)
