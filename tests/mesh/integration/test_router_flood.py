"""The router's Zenoh runtime under a flood sent with blocking congestion control (``mesh.config``
``ROUTER_RUNTIME``, what ``ptzcov sim`` gives its router).

With every Zenoh task on one worker (``SINGLE_WORKER_RUNTIME``, the companions' runtime) the router waits
for room in the subscriber's queue on the thread that would make the room: the publisher blocks for
Zenoh's 5 s, the subscriber gets nothing and its session lapses. Measured on this machine: 0 and 1 988 of
these 20 000 messages delivered in 35 s; with ``ROUTER_RUNTIME`` all of them in 0.1 s."""

from __future__ import annotations

import threading
import time

import pytest
import zenoh

from mesh.config import ROUTER_RUNTIME, MeshConfig, open_session
from tests.harness import running
from tests.mesh.helpers import free_port, start_router

pytestmark = pytest.mark.timeout(60)
MESSAGES = 20_000


def test_a_blocking_flood_through_the_router_arrives_whole_and_no_session_lapses() -> None:
    ep = f"tcp/127.0.0.1:{free_port()}"
    cfg = MeshConfig(swarm="flood", mode="client", connect=(ep,), lease_ms=1000)
    received = [0]
    lapses = [0]
    with running() as kids:
        start_router(kids, ep, "--lease-ms", "1000", prefix=("env", f"ZENOH_RUNTIME={ROUTER_RUNTIME}"))
        with open_session(cfg) as sub, open_session(cfg) as pub:
            sub.declare_subscriber("flood/x", lambda _s: received.__setitem__(0, received[0] + 1))
            deadline = time.monotonic() + 5
            while not list(sub.info.routers_zid()) and time.monotonic() < deadline:
                time.sleep(0.05)
            time.sleep(0.3)  # let the subscription reach the router
            stop = threading.Event()

            def watch() -> None:
                while not stop.wait(0.05):
                    lapses[0] += not list(sub.info.routers_zid())

            watcher = threading.Thread(target=watch)
            watcher.start()
            try:
                p = pub.declare_publisher("flood/x", congestion_control=zenoh.CongestionControl.BLOCK)
                t0 = time.monotonic()
                payload = b"s" * 300  # a state's size
                for _ in range(MESSAGES):
                    p.put(payload)
                sent_s = time.monotonic() - t0
                deadline = time.monotonic() + 10
                while received[0] < MESSAGES and time.monotonic() < deadline:
                    time.sleep(0.02)
            finally:
                stop.set()
                watcher.join(5)
    assert received[0] == MESSAGES, (received[0], sent_s)
    assert sent_s < 4.5  # never held for Zenoh's 5 s (wait_before_close), the sign of the stuck router
    assert lapses[0] == 0
