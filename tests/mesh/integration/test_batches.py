"""State batches (``mesh.batches``) through a real router to a drone, which validates them entry by entry."""

from __future__ import annotations

import contextlib
import time
from collections.abc import Iterator
from typing import Any

import pytest
import zenoh

from mesh import keys
from mesh.config import MeshConfig, open_session
from mesh.messages import encode
from mesh.node import DroneMeshNode
from tests.harness import running, wait_until
from tests.mesh.helpers import CAMERA, ORIGIN, free_port, square, start_router, state


@contextlib.contextmanager
def _batching_router(prefix: str, **node_kw: Any) -> Iterator[tuple[str, DroneMeshNode, zenoh.Session]]:
    """A router batching swarm states at 20 Hz, a drone taking its states from the batches, and a raw
    session to publish states as any drone would; yields (swarm, drone node, raw session)."""
    ep = f"tcp/127.0.0.1:{free_port()}"
    sw = f"{prefix}{int(time.time() * 1000) % 100000}"
    cfg = MeshConfig(swarm=sw, mode="client", connect=(ep,), lease_ms=1000, state_batches=True)
    raw_cfg = MeshConfig(swarm=sw, mode="client", connect=(ep,), lease_ms=1000)
    with running() as kids:
        start_router(kids, ep, "--lease-ms", "1000", "--swarm", sw, "--batch-states-hz", "20")
        with (DroneMeshNode(cfg, 1, origin=ORIGIN, poll_states=True, **node_kw) as node,
              open_session(raw_cfg) as raw):
            wait_until(lambda: raw.info.routers_zid(), 5)
            time.sleep(0.3)
            yield sw, node, raw
@pytest.mark.timeout(60)
def test_router_forwards_batches_that_the_drone_validates_entry_by_entry() -> None:
    """A router with ``--batch-states-hz`` forwards the newest state of each drone; a drone with
    ``state_batches`` takes them from there (and no longer one by one), validating each entry: a state
    forwarded under another drone's key is dropped as ``key_mismatch``, a replay as ``replay``."""
    with _batching_router("b") as (sw, node, raw):
        t = node.now()
        for seq in (1, 2, 3):  # within one batch period only the newest is forwarded
            raw.put(keys.state_key(sw, 5), encode(state(5, boot_id=9, seq=seq, t=t, footprint=square(0, 0, 5))))
        raw.put(keys.state_key(sw, 6), encode(state(8, boot_id=9, seq=1, t=t)))  # id 8 under key 6
        time.sleep(0.3)
        raw.put(keys.state_key(sw, 5), encode(state(5, boot_id=9, seq=2, t=t)))  # replay, next batch

        def settled() -> bool:
            node.drain_states()
            return node.drops.total() >= 2

        assert wait_until(settled, 5), node.drops.snapshot()
        n5 = node.neighbours.get(5, node.now())
        assert n5 is not None and n5.state.seq in (1, 2, 3)
        assert node.neighbours.get(6, node.now()) is None and node.neighbours.get(8, node.now()) is None
        assert node.drops.snapshot() == {"key_mismatch": 1, "replay": 1}
        assert node.drain_states() == 0
@pytest.mark.timeout(60)
def test_a_late_drain_opens_only_the_newest_batched_state_of_each_drone() -> None:
    """A tick that comes several batch periods late (a loaded machine) finds several batches waiting.
    It reads them newest first and opens each drone's newest entry only: the older ones are counted as
    superseded, never validated one by one, and the table holds the newest state."""
    with _batching_router("c") as (sw, node, raw):
        node.drain_states()
        t = node.now()
        raw.put(keys.state_key(sw, 6), encode(state(6, boot_id=4, seq=1, t=t)))  # in the oldest batch only
        for seq in range(1, 7):  # 150 ms apart: one batch each (20 Hz)
            raw.put(keys.state_key(sw, 5), encode(state(5, boot_id=9, seq=seq, t=node.now())))
            time.sleep(0.15)
        time.sleep(0.3)
        assert node.drain_states() >= 5  # the batches that waited
        n5, n6 = node.neighbours.get(5, node.now()), node.neighbours.get(6, node.now())
        assert n5 is not None and n5.state.seq == 6
        assert n6 is not None and n6.state.seq == 1  # an older batch still counts for the drones not in a newer one
        assert node.superseded_states == 5
        assert node.drops.snapshot() == {}


def _publish_own(node: DroneMeshNode) -> None:
    node.publish_state(x=0.0, y=0.0, z=40.0, yaw=0.0, pan=0.0, tilt=0.0, focal_mm=8.0, vx=0.0, vy=0.0, vz=0.0,
                       speed_limit_m_s=5.0, footprint=square(0, 0, 10), camera=CAMERA, force=True)
@pytest.mark.timeout(60)
@pytest.mark.parametrize(("drain_every_s", "drains"), [(0.1, 20), (0.6, 6)])
def test_a_far_neighbour_is_opened_only_as_often_as_it_must_to_stay_fresh(drain_every_s: float, drains: int) -> None:
    """With ``far_clearance_m``, a batched state of a drone far from us (position and footprint) is not
    opened while the held one is still fresh enough (``far_states_deferred``); a near one always is. The far
    drone's held state is renewed before it is ``quiet_after_s`` old, so it never drops out of the coverage
    set's freshness: drained every 0.1 s (a 10 Hz tick), and every 0.6 s (a starved one, as at 64 drones on
    two cores, where the deferral used to stop altogether)."""
    with _batching_router("f", far_clearance_m=25.0) as (sw, node, raw):
        _publish_own(node)
        node.drain_states()

        def put(drone_id: int, x: float, seq: int) -> None:
            st = state(drone_id, boot_id=3, seq=seq, t=node.now(), x=x, footprint=square(x, 0, 10))
            raw.put(keys.state_key(sw, drone_id), encode(st))

        def held(drone_id: int) -> tuple[int, bool] | None:
            n = node.neighbours.get(drone_id, node.now())
            return None if n is None else (n.state.seq, n.fresh)

        put(5, 500.0, 1)
        put(6, 30.0, 1)  # 30 m: within 25 m once both could close in at 5 m/s for a second
        assert wait_until(lambda: node.drain_states() >= 0 and held(5) == (1, True) and held(6) == (1, True), 5)
        seen_5, seen_6 = [], []
        seq = 1
        for _ in range(drains):  # a state of each every 0.1 s (as the batches come), a drain every drain_every_s
            _publish_own(node)
            for _ in range(round(drain_every_s / 0.1)):
                seq += 1
                put(5, 500.0, seq)
                put(6, 30.0, seq)
                time.sleep(0.1)
            node.drain_states()
            seen_5.append(held(5))
            seen_6.append(held(6))
        assert all(h is not None and h[1] for h in seen_5), seen_5  # always fresh
        renewals_5 = len({h[0] for h in seen_5 if h})
        assert 2 <= renewals_5 <= drains * drain_every_s / 0.8 + 1, seen_5  # renewed, but only every ≈ 0.9 s
        assert len({h[0] for h in seen_6 if h}) == drains, seen_6  # the near one: at every drain
        assert node.far_states_deferred >= 10
        assert node.drops.snapshot() == {}
