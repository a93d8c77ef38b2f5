"""Mesh neighbours handed to the controller (``companion.node.tick.mesh_to_controller_neighbour``)."""

from __future__ import annotations

from mesh.neighbours import NeighbourTable
from tests.mesh.helpers import square, state


def test_coverage_neighbours_go_to_the_controller_without_a_polygon() -> None:
    """The controller decides the overlap from the camera: no shapely polygon is built for a neighbour
    on the way (≈ 35 µs each); one known only for avoidance gets an empty footprint, which excludes it."""
    from companion.node.tick import mesh_to_controller_neighbour

    tb = NeighbourTable(own_id=1, quiet_after_s=2.0)
    tb.update(state(2, t=1000.0, footprint=square(15, 0, 10)), 1000.0)
    tb.set_alive(2, True)
    (n,) = tb.coverage_neighbours(square(0, 0, 10), 1000.0)
    assert mesh_to_controller_neighbour(n, True).footprint is None
    avoided = mesh_to_controller_neighbour(n, False).footprint
    assert avoided is not None and avoided.is_empty  # avoidance only
