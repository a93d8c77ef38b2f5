"""One covering companion shared by the bad-input and fuzzing tests (started once: it takes ~20 s)."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest

from tests.hostile.stack import Stack, running_stack, start_covering


@pytest.fixture(scope="session")
def covering(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Stack, Any]]:
    """(stack, the valid DensityConfig in force) with drone 1 covering in OFFBOARD."""
    with running_stack(tmp_path_factory.mktemp("covering")) as stack:
        yield stack, start_covering(stack)
