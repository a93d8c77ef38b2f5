"""The machine shared between pytest-xdist workers: most tests run two at a time, a test marked ``alone``
runs with no other test beside it.

The real-process tests mostly wait on simulated flights (the suite averages ~30 % of this 2-core machine), so
two run side by side at little cost. A few load the machine on purpose and judge its timing (the 32-drone
swarm, the soak's overruns): those take the machine for themselves.

Two ``flock`` files do it, shared by the workers of one run (``PYTEST_XDIST_TESTRUNUID``): every test holds
``shared`` (shared, or exclusive when ``alone``) for its setup, call and teardown; ``gate`` is held exclusively
by a waiting ``alone`` test, and briefly by each test on its way to ``shared``, so a stream of ordinary tests
cannot starve an ``alone`` one. Without xdist (``-n 0``) there is one test at a time and nothing to lock.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path


def lock_dir() -> Path | None:
    """Where this run's lock files live, or None when pytest runs without xdist workers."""
    run = os.environ.get("PYTEST_XDIST_TESTRUNUID")
    if not run or not os.environ.get("PYTEST_XDIST_WORKER"):
        return None
    return Path(tempfile.gettempdir()) / f"ptzcov-pytest-{run}"


@contextlib.contextmanager
def machine_share(alone: bool) -> Iterator[None]:
    """Hold the machine for one test: with the other workers' tests (``alone=False``) or for it alone."""
    d = lock_dir()
    if d is None:
        yield
        return
    d.mkdir(exist_ok=True)
    with open(d / "gate", "a+") as gate, open(d / "shared", "a+") as shared:
        fcntl.flock(gate, fcntl.LOCK_EX)
        try:
            fcntl.flock(shared, fcntl.LOCK_EX if alone else fcntl.LOCK_SH)
        finally:
            if not alone:
                fcntl.flock(gate, fcntl.LOCK_UN)
        try:
            yield
        finally:
            fcntl.flock(shared, fcntl.LOCK_UN)
            if alone:
                fcntl.flock(gate, fcntl.LOCK_UN)
