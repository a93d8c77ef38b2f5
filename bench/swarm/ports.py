"""Free loopback ports picked at run time (benches run next to other engineers' tests)."""

from __future__ import annotations

import socket

from companion.sim.procs import free_udp_block

__all__ = ["free_tcp_port", "free_udp_block"]


def free_tcp_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])
