"""State batches (``mesh.batches``): the wire format, and a real router forwarding them to a drone."""

from __future__ import annotations

import contextlib
import time
from collections.abc import Iterator

import msgpack
import pytest
import zenoh

from mesh import keys
from mesh.batches import decode_batch, encode_batch
from mesh.config import MeshConfig, open_session
from mesh.messages import InvalidMessage, encode
from mesh.node import DroneMeshNode
from tests.mesh.helpers import ORIGIN, children, free_port, square, start_router, state, wait_until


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
def _batching_router(prefix: str) -> Iterator[tuple[str, DroneMeshNode, zenoh.Session]]:
    """A router batching swarm states at 20 Hz, a drone taking its states from the batches, and a raw
    session to publish states as any drone would; yields (swarm, drone node, raw session)."""
    ep = f"tcp/127.0.0.1:{free_port()}"
    sw = f"{prefix}{int(time.time() * 1000) % 100000}"
    cfg = MeshConfig(swarm=sw, mode="client", connect=(ep,), lease_ms=1000, state_batches=True)
    raw_cfg = MeshConfig(swarm=sw, mode="client", connect=(ep,), lease_ms=1000)
    with children() as kids:
        start_router(kids, ep, "--lease-ms", "1000", "--swarm", sw, "--batch-states-hz", "20")
        with DroneMeshNode(cfg, 1, origin=ORIGIN, poll_states=True) as node, open_session(raw_cfg) as raw:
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
