"""pair_distances: the simulator's and the record replay's one measure of separation between drones."""

from __future__ import annotations

import numpy as np

from companion.coverage.avoidance import pair_distances


def test_pairs_in_order_horizontal_and_3d() -> None:
    states = np.array([
        [0.0, 0.0, 10.0, 0.0, 0.0, 0.0, 8.0],
        [3.0, 4.0, 10.0, 0.0, 0.0, 0.0, 8.0],
        [0.0, 0.0, 22.0, 0.0, 0.0, 0.0, 8.0],
    ])
    h, d3 = pair_distances(states)
    np.testing.assert_allclose(h, [5.0, 0.0, 5.0])  # (0, 1), (0, 2), (1, 2)
    np.testing.assert_allclose(d3, [5.0, 12.0, 13.0])


def test_fewer_than_two_drones_have_no_pairs() -> None:
    for states in (np.zeros((0, 7)), np.zeros((1, 7))):
        h, d3 = pair_distances(states)
        assert h.shape == d3.shape == (0,)
