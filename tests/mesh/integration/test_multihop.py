"""Multi-hop: drones in router mode on a line A–B–C–D of Linux network namespaces, no direct routes.

Created and deleted by the test (needs root and `ip netns`); traffic only on the veth links between
the namespaces. Positions from A reach D, each drone gets the footprints it needs (only adjacent
footprints overlap), and cutting B–C is noticed within the configured lease.
"""

from __future__ import annotations

import itertools
import json
import os
import shutil
import subprocess
import sys
import time
from collections.abc import Iterator
from typing import Any

import pytest

from mesh.config import MeshConfig
from tests.harness import ChildProcess, running
from tests.mesh.helpers import DRONE_PROC

LEASE_MS = 1000
NAMES = "abcd"


def _ip(*args: str) -> subprocess.CompletedProcess[bytes]:
    return subprocess.run(["ip", *args], capture_output=True, timeout=10)


def _netns_usable() -> str | None:
    if shutil.which("ip") is None:
        return "`ip` (iproute2) not installed"
    if os.geteuid() != 0:
        return "network namespaces need root"
    probe = f"ptzprobe{os.getpid()}"
    if _ip("netns", "add", probe).returncode != 0:
        return "`ip netns add` failed (no CAP_SYS_ADMIN?)"
    _ip("netns", "del", probe)
    return None


_why = _netns_usable()
pytestmark = [pytest.mark.timeout(120),
              pytest.mark.skipif(_why is not None, reason=f"multi-hop test skipped: {_why}")]


@pytest.fixture
def line() -> Iterator[dict[str, str]]:
    """Namespaces a-b-c-d joined by veth pairs; yields {name: namespace}. Deleted afterwards."""
    tag = f"{os.getpid() % 100000}"
    ns = {n: f"ptz{tag}{n}" for n in NAMES}
    try:
        for n in NAMES:
            assert _ip("netns", "add", ns[n]).returncode == 0
            _ip("-n", ns[n], "link", "set", "lo", "up")
        for i, (left, r) in enumerate(itertools.pairwise(NAMES), start=1):
            vl, vr = f"pz{tag}{left}{r}", f"pz{tag}{r}{left}"
            assert _ip("link", "add", vl, "netns", ns[left], "type", "veth", "peer", "name", vr,
                       "netns", ns[r]).returncode == 0
            _ip("-n", ns[left], "addr", "add", f"10.77.{i}.1/30", "dev", vl)
            _ip("-n", ns[r], "addr", "add", f"10.77.{i}.2/30", "dev", vr)
            _ip("-n", ns[left], "link", "set", vl, "up")
            _ip("-n", ns[r], "link", "set", vr, "up")
        yield ns
    finally:
        for n in NAMES:
            _ip("netns", "del", ns[n])


def drone_cfg(i: int) -> MeshConfig:
    """Drone i (0..3): listens on its own link addresses, connects only to the next hop."""
    listen = []
    if i > 0:
        listen.append(f"tcp/10.77.{i}.2:7447")
    if i < 3:
        listen.append(f"tcp/10.77.{i + 1}.1:7447")
    connect = (f"tcp/10.77.{i + 1}.2:7447",) if i < 3 else ()
    return MeshConfig(swarm="hop", mode="router", listen=tuple(listen), connect=connect, lease_ms=LEASE_MS,
                      quiet_after_s=0.5)


def test_line_of_four_routers(line: dict[str, str]) -> None:
    with running() as kids:
        procs: dict[int, ChildProcess] = {}
        for i, n in enumerate(NAMES):
            k = ChildProcess(["ip", "netns", "exec", line[n], sys.executable, str(DRONE_PROC), "--id", str(i + 1),
                              "--config", json.dumps(drone_cfg(i).to_dict()), "--x", str(15.0 * i), "--half", "10"],
                             name=f"drone-{i + 1}")
            kids.append(k)
            procs[i + 1] = k
        # No direct route from A to D: a ping across must fail.
        assert subprocess.run(["ip", "netns", "exec", line["a"], "ping", "-c1", "-W1", "10.77.3.2"],
                              capture_output=True, timeout=10).returncode != 0
        want = {1: [2], 2: [1, 3], 3: [2, 4], 4: [3]}
        for d, k in procs.items():
            others = [o for o in (1, 2, 3, 4) if o != d]
            def ready(r: dict[str, Any], o: list[int] = others, w: list[int] = want[d]) -> bool:
                return bool(r.get("coverage") == w and [a[0] for a in r["avoid"]] == o and r["alive"] == o)

            rep = k.wait_json(ready, 20)
            assert rep["drops"] == {}, rep
        # Cut B–C and time how long D takes to see A and B gone.
        tag = line["a"][3:-1]
        t_cut = time.monotonic()
        assert _ip("-n", line["b"], "link", "set", f"pz{tag}bc", "down").returncode == 0
        rep = procs[4].wait_json(lambda r: r.get("alive") == [3], LEASE_MS / 1000 + 3.0)
        noticed_s = time.monotonic() - t_cut
        assert noticed_s <= LEASE_MS / 1000 + 1.5, noticed_s
        assert rep["coverage"] == [3]
        # A and B are out of D's coverage set but still in its avoidance set (last position + growing radius).
        assert [a[0] for a in rep["avoid"]] == [1, 2, 3]
        print(f"B-C cut noticed at D after {noticed_s:.2f} s (lease {LEASE_MS} ms)")
