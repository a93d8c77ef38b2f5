"""The neighbour table (``mesh.neighbours``): coverage and avoidance neighbours, loss, footprint relevance,
convexity, bounds."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import Polygon

from mesh.neighbours import NeighbourTable
from tests.mesh.helpers import square, state


def test_neighbour_table_coverage_avoidance_and_loss() -> None:
    tb = NeighbourTable(own_id=1, quiet_after_s=1.0, forget_after_s=10.0)
    own_fp = square(0, 0, 10)
    t0 = 1000.0
    tb.update(state(2, t=t0, x=15, footprint=square(15, 0, 10)), t0)  # overlaps
    tb.update(state(3, t=t0, x=100, footprint=square(100, 0, 10)), t0)  # far
    tb.update(state(1, t=t0), t0)  # our own id is never a neighbour
    for d in (2, 3):
        tb.set_alive(d, True)
    ids = lambda ns: [n.drone_id for n in ns]  # noqa: E731
    assert ids(tb.coverage_neighbours(own_fp, t0)) == [2]
    assert ids(tb.avoidance_neighbours((0, 0, 40), 50.0, t0)) == [2]
    assert ids(tb.avoidance_neighbours((0, 0, 40), 200.0, t0)) == [2, 3]
    # Token lost: out of coverage at once, still in avoidance.
    tb.set_alive(2, False)
    assert ids(tb.coverage_neighbours(own_fp, t0)) == []
    assert ids(tb.avoidance_neighbours((0, 0, 40), 50.0, t0)) == [2]
    tb.set_alive(2, True)
    # Quiet: out of coverage after quiet_after_s; avoidance radius grows with speed limit x age.
    later = t0 + 5.0
    assert tb.coverage_neighbours(own_fp, later) == []
    n3 = tb.get(3, later)
    assert n3 is not None and n3.uncertainty_m == pytest.approx(25.0)
    assert ids(tb.avoidance_neighbours((0, 0, 40), 80.0, later)) == [2, 3]  # 100 - 25 <= 80
    assert ids(tb.avoidance_neighbours((0, 0, 40), 70.0, later)) == [2]
    # Heard again: back in coverage.
    tb.update(state(2, seq=2, t=later, x=15, footprint=square(15, 0, 10)), later)
    assert ids(tb.coverage_neighbours(own_fp, later)) == [2]
    # Forgotten after forget_after_s.
    assert tb.prune(t0 + 11.0) == [3]


def test_neighbour_footprint_relevance_grows_with_age() -> None:
    tb = NeighbourTable(own_id=1, quiet_after_s=2.0)
    tb.update(state(2, t=0.0 + 1000, footprint=square(25, 0, 10), speed_limit_m_s=5.0), 1000.0)
    tb.set_alive(2, True)
    own = square(0, 0, 10)  # 5 m gap between footprints
    assert tb.coverage_neighbours(own, 1000.0) == []
    assert [n.drone_id for n in tb.coverage_neighbours(own, 1001.5)] == [2]  # could have moved 7.5 m


def _convex_ring(cx: float, cy: float, half_l: float, half_w: float, turn: float, skew: float,
                 clockwise: bool) -> list[tuple[float, float]]:
    """A rotated, skewed quadrilateral (a camera footprint's shape), in either orientation."""
    import math

    c, s_ = math.cos(turn), math.sin(turn)
    corners = [(-half_l, -half_w), (half_l + skew, -half_w), (half_l, half_w), (-half_l - skew, half_w)]
    ring = [(cx + c * x - s_ * y, cy + s_ * x + c * y) for x, y in corners]
    return ring[::-1] if clockwise else ring


ring_args = st.tuples(st.floats(-60, 60), st.floats(-60, 60), st.floats(1, 30), st.floats(1, 30),
                      st.floats(0, 6.3), st.floats(0, 0.9), st.booleans())


@settings(max_examples=400, deadline=None)
@given(ring_args, ring_args, st.floats(0, 20))
def test_convex_within_agrees_with_the_shapely_distance(
    a_args: tuple[float, float, float, float, float, float, bool],
    b_args: tuple[float, float, float, float, float, float, bool], reach: float,
) -> None:
    """The plain-float overlap test of two convex footprints gives shapely's answer, up to 1e-9 m."""
    from mesh.neighbours import convex_within

    ax, ay, al, aw, at, ask, acw = a_args
    bx, by, bl, bw, bt, bsk, bcw = b_args
    a = _convex_ring(ax, ay, al, aw, at, ask * al, acw)
    b = _convex_ring(bx, by, bl, bw, bt, bsk * bl, bcw)
    distance = Polygon(a).distance(Polygon(b))
    got = convex_within(a, b, reach)
    if abs(distance - reach) > 1e-9:
        assert got == (distance <= reach), (distance, reach)


def test_coverage_neighbours_with_a_footprint_that_is_not_convex() -> None:
    """A valid non-convex footprint (an L) is tested with its exact shape, not a convex stand-in."""
    tb = NeighbourTable(own_id=1, quiet_after_s=5.0)
    ell = ((0.0, 0.0), (30.0, 0.0), (30.0, 10.0), (10.0, 10.0), (10.0, 30.0), (0.0, 30.0))
    tb.update(state(2, t=1000.0, footprint=ell), 1000.0)
    tb.set_alive(2, True)
    inside_the_notch = square(22, 22, 4)  # within the L's bounding box and convex hull, 8 m from the L
    assert tb.coverage_neighbours(inside_the_notch, 1000.0, margin_m=7.0) == []
    assert [n.drone_id for n in tb.coverage_neighbours(inside_the_notch, 1000.0, margin_m=8.5)] == [2]


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.floats(-200, 200), st.floats(-200, 200), st.floats(1, 30), st.floats(0, 3)),
                min_size=1, max_size=12),
       st.floats(0, 20))
def test_coverage_neighbours_box_prefilter_changes_nothing(
    nbrs: list[tuple[float, float, float, float]], margin: float
) -> None:
    """The bounding-box shortcut in ``coverage_neighbours`` only skips what the exact footprint distance
    would skip too (it is a lower bound)."""
    from shapely.geometry import Polygon

    t = 1000.0
    tb = NeighbourTable(own_id=1, quiet_after_s=5.0)
    own = square(0, 0, 12)
    for i, (x, y, half, age) in enumerate(nbrs, start=2):
        tb.update(state(i, t=t - age, x=x, y=y, footprint=square(x, y, half)), t)
        tb.set_alive(i, True)
    got = [n.drone_id for n in tb.coverage_neighbours(own, t, margin_m=margin)]
    want = [n.drone_id for n in tb.all(t) if n.fresh
            and Polygon(own).distance(Polygon(n.state.footprint)) <= margin + n.uncertainty_m]
    assert got == want


def test_neighbour_table_is_bounded() -> None:
    tb = NeighbourTable(own_id=1, max_entries=3, quiet_after_s=1.0)
    for d in (2, 3, 4):
        assert tb.update(state(d, t=1000.0), 1000.0)
        tb.set_alive(d, True)
    assert not tb.update(state(5, t=1000.0), 1000.0)  # full of live, fresh neighbours
    tb.set_alive(3, False)
    assert tb.update(state(5, t=1000.0), 1000.0)  # evicts the lost one
    assert sorted(n.drone_id for n in tb.all(1000.0)) == [2, 4, 5]
