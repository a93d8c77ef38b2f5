"""State batches (``mesh.batches``): the wire format, and a real router forwarding them to a drone."""

from __future__ import annotations

import contextlib
import time
from collections.abc import Iterator
from typing import Any

import msgpack
import pytest
import zenoh

from mesh import keys
from mesh.batches import decode_batch, encode_batch
from mesh.config import MeshConfig, open_session
from mesh.messages import InvalidMessage, encode
from mesh.node import DroneMeshNode
from tests.mesh.helpers import CAMERA, ORIGIN, children, free_port, square, start_router, state, wait_until


def test_batch_round_trip_and_malformed_batches_refused() -> None:
    entries = [(2, encode(state(2))), (7, encode(state(7)))]
    assert decode_batch(encode_batch(entries)) == entries
    bad = [
        b"\x93garbage",
        msgpack.packb({"v": 99, "kind": "states", "states": []}),
        msgpack.packb({"v": 1, "kind": "state", "states": []}),
        msgpack.packb({"v": 1, "kind": "states", "states": [[0, b"x"]]}),  # drone id 0
        msgpack.packb({"v": 1, "kind": "states", "states": [[3, "not bytes"]]}),
        msgpack.packb({"v": 1, "kind": "states", "states": [[3, b"x" * 5000]]}),  # over a state's cap
        msgpack.packb({"v": 1, "kind": "states", "states": [[i, b"x"] for i in range(1, 70)]}),  # > 64 entries
    ]
    for data in bad:
        with pytest.raises(InvalidMessage):
            decode_batch(data)


@contextlib.contextmanager
def _batching_router(prefix: str, **node_kw: Any) -> Iterator[tuple[str, DroneMeshNode, zenoh.Session]]:
    """A router batching swarm states at 20 Hz, a drone taking its states from the batches, and a raw
    session to publish states as any drone would; yields (swarm, drone node, raw session)."""
    ep = f"tcp/127.0.0.1:{free_port()}"
    sw = f"{prefix}{int(time.time() * 1000) % 100000}"
    cfg = MeshConfig(swarm=sw, mode="client", connect=(ep,), lease_ms=1000, state_batches=True)
    raw_cfg = MeshConfig(swarm=sw, mode="client", connect=(ep,), lease_ms=1000)
    with children() as kids:
        start_router(kids, ep, "--lease-ms", "1000", "--swarm", sw, "--batch-states-hz", "20")
        with (DroneMeshNode(cfg, 1, origin=ORIGIN, poll_states=True, **node_kw) as node,
              open_session(raw_cfg) as raw):
            wait_until(lambda: raw.info.routers_zid(), 5)
            time.sleep(0.3)
            yield sw, node, raw


@pytest.mark.integration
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


@pytest.mark.integration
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


@pytest.mark.integration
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


def test_far_ids_come_from_the_held_states_and_both_speed_limits() -> None:
    """Far: held state younger than ``younger_than_s`` and, after both drones close in at their speed
    limits for ``travel_s``, still beyond the clearance (position) and the margin (footprint boxes)."""
    from mesh.neighbours import NeighbourTable

    tb = NeighbourTable(own_id=1)
    own = state(1, t=1000.0, x=0.0, footprint=square(0, 0, 10), speed_limit_m_s=5.0)
    for drone_id, x, t in ((2, 200.0, 1000.0), (3, 60.0, 1000.0), (4, 200.0, 999.0), (5, 70.0, 1000.0)):
        tb.update(state(drone_id, t=t, x=x, footprint=square(x, 0, 10), speed_limit_m_s=5.0), 1000.0)
    # travel = 1.0 × (5 + 5) = 10 m; clearance 25 m, footprint margin 30 m
    far = tb.far_ids(own, 1000.0, 25.0, 30.0, younger_than_s=0.5, travel_s=1.0)
    assert 2 in far  # 200 m away, its state fresh
    assert 4 not in far  # far, but its held state is 1 s old (over 0.5 s): open the next one
    assert 3 not in far  # 60 − 10 > 25, but the footprint boxes are 40 − 10 = 30 m apart: not beyond 30
    assert 5 in far  # 70 m, boxes 50 − 10 = 40 m > 30
