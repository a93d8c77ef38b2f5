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
        tx.sendto(b"first", rx.getsockname())  # the kernel may turn stamping on only after a first packet
        rx_stamps.recv_stamped(rx, 2048)
        sent = time.monotonic()
        tx.sendto(b"position", rx.getsockname())
        time.sleep(0.08)  # it waits in the socket, as telemetry does between two ticks
        read = time.monotonic()
        data, address, stamp = rx_stamps.recv_stamped(rx, 2048)
        assert data == b"position" and address[1] == tx.getsockname()[1]
        assert stamp is not None
        arrived = rx_stamps.to_monotonic(stamp)
        assert sent - 0.002 <= arrived <= sent + 0.02, (arrived - sent, read - sent)
        assert read - arrived > 0.06  # not the time it was read


def test_an_unstamped_socket_gives_no_time() -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as rx, socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
        rx.bind(("127.0.0.1", 0))
        tx.sendto(b"x", rx.getsockname())
        time.sleep(0.01)
        assert rx_stamps.recv_stamped(rx, 2048)[2] is None
