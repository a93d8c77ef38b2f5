"""Kernel receive stamps (``companion.vehicle.rx_stamps``): a datagram's arrival, not the time it was read."""

from __future__ import annotations

import socket
import sys
import time

import pytest

from companion.vehicle import rx_stamps

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="SO_TIMESTAMPNS is Linux's")


def test_a_datagram_that_waited_in_the_socket_carries_its_arrival_time() -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as rx, socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
        rx.bind(("127.0.0.1", 0))
        assert rx_stamps.enable(rx)
        # Linux turns arrival stamping on in deferred work; until then a datagram is stamped when it is
        # read. Wait (bounded) until a datagram that waited 20 ms shows it.
        for _ in range(50):
            tx.sendto(b"warm-up", rx.getsockname())
            time.sleep(0.02)
            read = time.monotonic()
            stamp = rx_stamps.recv_stamped(rx, 2048)[2]
            if stamp is not None and read - rx_stamps.to_monotonic(stamp) > 0.015:
                break
        else:
            raise AssertionError("the kernel never stamped a datagram on arrival")
        sent = time.monotonic()
        tx.sendto(b"position", rx.getsockname())
        time.sleep(0.08)  # it waits in the socket, as telemetry does between two ticks
        read = time.monotonic()
        data, address, stamp = rx_stamps.recv_stamped(rx, 2048)
        assert data == b"position" and address[1] == tx.getsockname()[1]
        assert stamp is not None
        arrived = rx_stamps.to_monotonic(stamp)
        # at its send (loopback delivers within sendto, or soon after under load), long before it was read
        assert sent - 0.002 <= arrived and read - arrived > 0.04, (arrived - sent, read - sent)


def test_an_unstamped_socket_gives_no_time() -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as rx, socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
        rx.bind(("127.0.0.1", 0))
        tx.sendto(b"x", rx.getsockname())
        time.sleep(0.01)
        assert rx_stamps.recv_stamped(rx, 2048)[2] is None
