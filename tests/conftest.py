"""The suite's root: the harness's fixtures, the ``integration`` marker by directory, the log tails of a
failed test's child processes in its report, and how tests share the machine under pytest-xdist (``-n 2``):
one worker per shared fixture (``xdist_group``), and a test marked ``alone`` with no other beside it."""

from __future__ import annotations

import os
from collections.abc import Generator
from pathlib import Path

import pytest

from tests.harness import proc
from tests.harness.machine import machine_share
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
        group = shared_fixture_group(item)
        if group is not None:
            item.add_marker(pytest.mark.xdist_group(group))


def shared_fixture_group(item: pytest.Item) -> str | None:
    """The xdist group that keeps the tests sharing one of our module or session fixtures (a running sim, a
    covering companion) on one worker, so it starts once: the fixture's name for a session fixture, else the
    test's module; None for a test that shares nothing (it may run on any worker)."""
    info = getattr(item, "_fixtureinfo", None)
    if info is None:
        return None
    module = False
    for name in getattr(item, "fixturenames", ()):
        for fd in info.name2fixturedefs.get(name, ()):
            if not fd.baseid or name in _PER_WORKER_FIXTURES:  # pytest's own, or cheap to repeat per worker
                continue
            if fd.scope == "session":
                return f"session:{name}"
            module = module or fd.scope in ("package", "module")
    return f"module:{item.nodeid.split('::')[0]}" if module else None


_PER_WORKER_FIXTURES = {"_child_logs", "paper_problem"}


@pytest.hookimpl(wrapper=True)
def pytest_runtest_protocol(item: pytest.Item, nextitem: pytest.Item | None) -> Generator[None, object, object]:
    """Setup, call and teardown of one test, with its share of the machine (``tests/harness/machine.py``)."""
    with machine_share(alone=item.get_closest_marker("alone") is not None):
        return (yield)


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
