"""Test-only mesh fault injection on the companion's own outgoing traffic (``[sim] mesh_loss_pct`` and
``mesh_latency_ms``; docs/config.md).

``LossyPublisher(publisher, loss_pct, latency_s)`` stands in for a Zenoh publisher: each ``put`` is dropped
with probability ``loss_pct`` / 100, and the others are delivered ``latency_s`` (wall seconds) later by one
daemon thread, in order. The message was stamped when it was built, so a receiver sees the delay as age,
exactly as on a slow radio. With every companion of a swarm configured alike, every link of the mesh is
lossy and late. Never set these on a real drone.
"""

from __future__ import annotations

import collections
import random
import threading
import time
from typing import Any


class LossyPublisher:
    """Drops and delays ``put`` calls to ``publisher`` (anything with ``put(bytes)``)."""

    def __init__(self, publisher: Any, loss_pct: float, latency_s: float, seed: int | None = None) -> None:
        self._pub = publisher
        self._loss = max(0.0, min(loss_pct, 100.0)) / 100.0
        self._latency_s = max(0.0, latency_s)
        self._rng = random.Random(seed)
        self._queue: collections.deque[tuple[float, bytes]] = collections.deque()
        self._wake = threading.Condition()
        self._closed = False
        self.dropped = 0
        self._thread: threading.Thread | None = None
        if self._latency_s > 0:
            self._thread = threading.Thread(target=self._deliver, name="mesh-latency", daemon=True)
            self._thread.start()

    def put(self, data: bytes) -> None:
        if self._rng.random() < self._loss:
            self.dropped += 1
            return
        if self._thread is None:
            self._pub.put(data)
            return
        with self._wake:
            self._queue.append((time.monotonic() + self._latency_s, data))
            self._wake.notify()

    def _deliver(self) -> None:
        while True:
            with self._wake:
                while not self._queue and not self._closed:
                    self._wake.wait(0.5)
                if self._closed:
                    return
                due, data = self._queue[0]
                wait = due - time.monotonic()
                if wait > 0:
                    self._wake.wait(wait)
                    continue
                self._queue.popleft()
            try:
                self._pub.put(data)
            except Exception:  # the session closed under us: nothing left to deliver to
                return

    def close(self) -> None:
        with self._wake:
            self._closed = True
            self._wake.notify()

    def __getattr__(self, name: str) -> Any:  # undeclare() and the rest go to the real publisher
        return getattr(self._pub, name)
