"""The ``mav_factory`` fixture: pymavlink clients of the vehicle model, closed when the test ends (the
vehicle model itself: the harness's ``vehicle_model`` / ``vehicle_models``)."""

from __future__ import annotations

from collections.abc import Callable, Iterator

import pytest

from tests.sitl_mock.integration.mav import MavClient


@pytest.fixture
def mav_factory() -> Iterator[Callable[..., MavClient]]:
    clients: list[MavClient] = []

    def factory(port: int, **kw: object) -> MavClient:
        c = MavClient(port, **kw)  # type: ignore[arg-type]
        clients.append(c)
        return c

    try:
        yield factory
    finally:
        for c in clients:
            c.close()
