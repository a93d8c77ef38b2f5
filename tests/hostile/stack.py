"""One running companion for the hostile-input tests: vehicle model + Zenoh router + ``ptzcov companion``
(drone 1) + an operator client, on free loopback ports, optionally with mTLS + ACL and MAVLink signing.

Every process is started by exec and stopped by pid (companion first, so it leaves its vehicle holding).
"""

from __future__ import annotations

import contextlib
import json
import os
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from companion.sim.configs import to_toml
from companion.sim.procs import free_port, python_argv
from tests.harness import FAST_CLIMB_PX4, ChildProcess, start_vehicle_model, wait_until
from tests.harness.proc import stop_all
from tests.node.helpers import good_config

SWARM = "t"
ORIGIN = (47.397742, 8.545594, 488.0)
REGION = ((-200.0, -200.0), (200.0, -200.0), (200.0, 200.0), (-200.0, 200.0))
#: the valid map every test starts from: a hotspot 30 m east, so the drone flies east
GOOD_DENSITY: dict[str, Any] = {"gaussian": [{"weight": 1.0, "center": [30.0, 0.0], "scale": [20.0, 20.0]}]}
ENV = {"OPENBLAS_NUM_THREADS": "1", "PYTHONUNBUFFERED": "1"}


@dataclass
class Stack:
    """What a test needs of the running stack."""

    dir: Path
    endpoint: str
    control_port: int
    vehicle_port: int
    operator_key: Path
    operator_pub: Path
    record: Path
    op: Any  # mesh.OperatorClient
    companion: ChildProcess
    children: list[ChildProcess] = field(default_factory=list)

    def records(self, kind: str | None = None) -> list[dict[str, Any]]:
        """The companion's flight record so far (flushed about once a second)."""
        out: list[dict[str, Any]] = []
        if not self.record.exists():
            return out
        for line in self.record.read_text().splitlines():
            with contextlib.suppress(ValueError):
                rec = json.loads(line)
                if kind is None or rec.get("type") == kind:
                    out.append(rec)
        return out

    def status(self, wait_s: float = 1.5) -> Any:
        """Drone 1's latest DroneStatus as the operator sees it (None if not heard)."""
        view = self.op.swarm_status(wait_s=wait_s).get(1)
        return None if view is None else view.status


def _mesh_env(router: bool = False) -> dict[str, str]:
    """The environment ``ptzcov sim`` gives its companions, or its router."""
    from mesh.config import ROUTER_RUNTIME, SINGLE_WORKER_RUNTIME

    return {**ENV, "ZENOH_RUNTIME": ROUTER_RUNTIME if router else SINGLE_WORKER_RUNTIME}


@contextlib.contextmanager
def running_stack(d: Path, *, pki: Path | None = None, mavlink_key: Path | None = None, speed: float = 2.0,
                  before_companion: Callable[[str], None] | None = None,
                  vehicle_local_port: int = 0) -> Iterator[Stack]:
    """Start the stack; ``pki`` (with swarm-ca, router, operator, drone-1 certificates and acl.json) turns on
    mTLS + ACL, ``mavlink_key`` MAVLink signing on the vehicle link. ``before_companion(endpoint)`` runs
    once the router is up, before the companion starts (e.g. to plant a hostile peer); the vehicle sends from
    ``vehicle_local_port`` (0: any)."""
    from mesh import MeshConfig, OperatorClient, load_private_key
    from mesh.config import TlsConfig
    from mesh.signing import generate_keypair

    children: list[ChildProcess] = []
    op = None
    try:
        sitl = start_vehicle_model(params=FAST_CLIMB_PX4, speed=speed, local_port_base=vehicle_local_port,
                                   # PX4 signs from v1.17 on (v1.14-v1.16 have no signing: docs/sitl.md)
                                   extra=["--signing-key", str(mavlink_key), "--firmware-version", "1.18.0"]
                                   if mavlink_key is not None else [],
                                   log_path=d / "logs" / "sitl.log")
        children.append(sitl.child)
        vport, control, mesh_port = sitl.port, sitl.control_port, free_port()
        scheme = "tls" if pki is not None else "tcp"
        endpoint = f"{scheme}/127.0.0.1:{mesh_port}"
        router_argv = python_argv("-m", "mesh.router", "--listen", endpoint, "--lease-ms", "1000")
        if pki is not None:
            router_argv += ["--tls-ca", str(pki / "swarm-ca.pem"), "--tls-cert", str(pki / "router.pem"),
                            "--tls-key", str(pki / "router.key"), "--acl", str(pki / "acl.json")]
        router = ChildProcess(router_argv, "router", d / "logs" / "router.log", _mesh_env(router=True))
        children.append(router)
        router.wait_ready("READY", 30)
        if pki is not None:
            key, pub = pki / "op.key", pki / "op.pub"
        else:
            key, pub = generate_keypair(d / "operator")
        mesh: dict[str, Any] = {"swarm": SWARM, "connect": [endpoint], "operator_public_key": str(pub),
                                "lease_ms": 1000}
        if pki is not None:
            mesh["tls"] = {"ca": str(pki / "swarm-ca.pem"), "cert": str(pki / "drone-1.pem"),
                           "key": str(pki / "drone-1.key"), "mtls": True}
        vehicle: dict[str, Any] = {"connection": f"udpin://127.0.0.1:{vport}"}
        if mavlink_key is not None:
            vehicle["signing_key"] = str(mavlink_key)
        record = d / "rec.jsonl"
        doc = good_config(drone={"id": 1, "free": ["x", "y", "z"]}, vehicle=vehicle, mesh=mesh, flight={"takeoff_altitude_m": 12.0},
                          record={"path": str(record)}, sim={"time_scale": speed})
        cfg_path = d / "drone-1.toml"
        cfg_path.write_text(to_toml(doc))
        if before_companion is not None:
            before_companion(endpoint)
        comp = ChildProcess(python_argv("-m", "companion.cli", "companion", "--config", str(cfg_path)), "companion",
                            d / "logs" / "companion.log", _mesh_env())
        children.append(comp)
        tls = None
        if pki is not None:
            tls = TlsConfig(ca=str(pki / "swarm-ca.pem"), cert=str(pki / "operator.pem"),
                            key=str(pki / "operator.key"))
        op = OperatorClient(MeshConfig(swarm=SWARM, mode="client", connect=(endpoint,), tls=tls, lease_ms=1000,
                                       time_scale=speed), load_private_key(key)).open()
        yield Stack(d, endpoint, control, vport, key, pub, record, op, comp, children)
    finally:
        if op is not None:
            op.close()
        stop_all([c for c in children if c.name == "companion"])
        stop_all([c for c in children if c.name != "companion"])


def publish_good_map(stack: Stack) -> Any:
    """The valid map; returns the published DensityConfig."""
    return stack.op.publish_density(region=list(REGION), density=GOOD_DENSITY, origin=ORIGIN, baseline=1000.0,
                                    aoi_threshold=0.36787944, target_coverage=0.9)


def start_covering(stack: Stack, timeout_s: float = 90.0) -> Any:
    """Publish the valid map, command start, wait until the drone covers in OFFBOARD; returns the map."""
    from sitl_mock.control import ControlClient

    op, comp = stack.op, stack.companion
    wait_until(lambda: 1 in op.alive_ids(timeout_s=0.3), 40, 0.2, message=lambda: comp.tail())
    cfg = publish_good_map(stack)
    res = op.command("start", 1, timeout_s=15.0)
    assert res.acks and res.acks[1].accepted, (res, comp.tail())
    with ControlClient(stack.control_port) as cc:
        wait_until(lambda: cc.truth(0)["z"] > 11.0 and cc.truth(0)["behaviour"] == "offboard", timeout_s, 0.2)
    wait_until(lambda: any(e["event"] == "state" and e["detail"].startswith("covering")
                            for e in stack.records("event")), 10, 0.2, message=lambda: comp.tail())
    return cfg


def write_mavlink_key(path: Path) -> Path:
    """A 32-byte MAVLink signing key as 64 hex digits, mode 0600."""
    path.write_text(os.urandom(32).hex() + "\n")
    path.chmod(0o600)
    return path
