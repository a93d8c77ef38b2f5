"""The suite's root: the harness's fixtures, the ``integration`` marker by directory, and the log tails of
a failed test's child processes in its report."""

from __future__ import annotations

import os
from collections.abc import Generator
from pathlib import Path

import pytest

from tests.harness import proc
from tests.harness.vehicle_model import vehicle_model, vehicle_models

__all__ = ["vehicle_model", "vehicle_models"]

os.environ.setdefault("MAVLINK20", "1")  # pymavlink: speak MAVLink 2 (gimbal v2 messages, signing)

TESTS = Path(__file__).resolve().parent
#: the directories of real-process tests (real processes talking real MAVLink / Zenoh on loopback):
#: these top-level ones, and every ``integration`` folder of a package's tests (``tests/mesh/integration``)
INTEGRATION_DIRS = ("e2e", "faults", "hostile", "scale")


def is_integration(path: Path) -> bool:
    try:
        parts = path.resolve().relative_to(TESTS).parts[:-1]
    except ValueError:
        return False
    return bool(parts) and (parts[0] in INTEGRATION_DIRS or "integration" in parts)


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        if is_integration(Path(str(item.path))):
            item.add_marker(pytest.mark.integration)


@pytest.fixture(scope="session", autouse=True)
def _child_logs(tmp_path_factory: pytest.TempPathFactory) -> None:
    """The logs of children started without a ``log_path`` go to this session's temporary directory."""
    proc.LOG_DIR = tmp_path_factory.mktemp("children")


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_setup(item: pytest.Item) -> None:
    _first_child[item.nodeid] = len(proc.STARTED)


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(item: pytest.Item,
                              call: pytest.CallInfo[None]) -> Generator[None, pytest.TestReport, pytest.TestReport]:
    """A failed phase's report gets the log tail of every child started since the test's setup began and
    of every older child still running (a module or session fixture's)."""
    rep = yield
    if rep.failed:
        first = _first_child.get(item.nodeid, 0)
        for k, c in enumerate(proc.STARTED):
            if k >= first or c.alive():
                rep.sections.append((f"{c.name} (pid {c.pid}, exit {c.proc.poll()}) log {c.log_path}", c.tail()))
    return rep


_first_child: dict[str, int] = {}  # test nodeid -> index in proc.STARTED of its first child
