"""State batches (``mesh.batches``): the wire format, and far neighbours (``mesh.neighbours``); a real
router forwarding batches: ``tests/mesh/integration/test_batches.py``."""

from __future__ import annotations

import msgpack
import pytest

from mesh.batches import decode_batch, encode_batch
from mesh.messages import InvalidMessage, encode
from tests.mesh.helpers import square, state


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
