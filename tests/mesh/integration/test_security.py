"""mTLS with a swarm CA, the ACL, and their refusals — a router with both, real clients on loopback."""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh

from mesh import keys
from mesh.acl import swarm_acl
from mesh.config import MeshConfig, TlsConfig, open_session
from mesh.messages import DensityConfig, encode
from mesh.node import DroneMeshNode
from mesh.operator import OperatorClient
from mesh.signing import generate_keypair, load_private_key, sign
from tests.harness import running, wait_until
from tests.mesh.certs import make_ca, make_cert, openssl_available
from tests.mesh.helpers import CAMERA, ORIGIN, free_port, square, start_router

pytestmark = [pytest.mark.timeout(120),
              pytest.mark.skipif(not openssl_available(), reason="openssl not installed")]
SWARM = "sec"


@pytest.fixture(scope="module")
def pki(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("pki")
    make_ca(d, "swarm-ca")
    make_ca(d, "rogue-ca")
    for cn in ("router", "operator", "drone-1", "drone-2"):
        make_cert(d, cn, "swarm-ca")
    make_cert(d, "operator", "rogue-ca", file="rogue-operator")  # the right name from the wrong CA
    (d / "acl.json").write_text(json.dumps(swarm_acl([1, 2])))
    generate_keypair(d / "op")
    return d


@pytest.fixture(scope="module")
def router(pki: Path) -> Iterator[str]:
    ep = f"tls/127.0.0.1:{free_port()}"
    with running() as kids:
        start_router(kids, ep, "--tls-ca", str(pki / "swarm-ca.pem"), "--tls-cert", str(pki / "router.pem"),
                     "--tls-key", str(pki / "router.key"), "--acl", str(pki / "acl.json"),
                     "--lease-ms", "1000")
        yield ep


def cfg_for(pki: Path, router: str, name: str | None, ca: str = "swarm-ca") -> MeshConfig:
    tls = TlsConfig(ca=str(pki / f"{ca}.pem"), cert=str(pki / f"{name}.pem") if name else None,
                    key=str(pki / f"{name}.key") if name else None)
    return MeshConfig(swarm=SWARM, mode="client", connect=(router,), tls=tls, lease_ms=1000,
                      operator_public_key=str(pki / "op.pub"))


def joins(cfg: MeshConfig) -> bool:
    try:
        with open_session(cfg) as s:
            wait_until(lambda: s.info.routers_zid(), 1.0, 0.02, message="a router")
            return True
    except (zenoh.ZError, AssertionError):  # refused, or no router within 1 s
        return False


def test_only_a_certificate_from_the_swarm_ca_joins(pki: Path, router: str) -> None:
    assert joins(cfg_for(pki, router, "drone-1"))
    assert not joins(cfg_for(pki, router, None))  # no client certificate
    assert not joins(cfg_for(pki, router, "rogue-operator"))  # operator's CN, signed by another CA
    assert not joins(cfg_for(pki, router, "drone-1", ca="rogue-ca"))  # does not trust the router
    plain = MeshConfig(swarm=SWARM, mode="client", connect=(router.replace("tls/", "tcp/"),))
    assert not joins(plain)  # plain TCP to the TLS port


def test_acl_lets_each_identity_put_only_on_its_own_keys(pki: Path, router: str) -> None:
    sk = load_private_key(pki / "op.key")
    fp = square(0, 0, 10)
    with DroneMeshNode(cfg_for(pki, router, "drone-1"), 1, origin=ORIGIN) as d1, \
            DroneMeshNode(cfg_for(pki, router, "drone-2"), 2, origin=ORIGIN) as d2:
        time.sleep(0.5)

        def pub1() -> int:
            st = d1.publish_state(x=0, y=0, z=40, yaw=0, pan=0, tilt=0, focal_mm=8, vx=0, vy=0, vz=0,
                                  speed_limit_m_s=5, footprint=fp, camera=CAMERA, force=True)
            assert st is not None
            return st.seq

        seq = pub1()
        wait_until(lambda: d2.neighbours.get(1, d2.now()) is not None, 5, 0.02, message="drone 1's own state denied")
        # Drone 1 tries the operator's keys (even with a genuinely signed message) and drone 3's keys.
        dk = keys.density_key(SWARM)
        genuine = sign(DensityConfig(boot_id=9, seq=1, t=d1.now(), region=square(0, 0, 100), density={},
                                     origin=ORIGIN, baseline=1000.0), dk, sk)
        d1.session.put(dk, genuine)
        d1.session.put(keys.cmd_key(SWARM, "all"), b"\x80")
        forged = d1.last_state
        assert forged is not None
        d1.session.put(keys.state_key(SWARM, 3), encode(dataclasses.replace(forged, drone_id=3)))
        tok = d1.session.liveliness().declare_token(keys.alive_key(SWARM, 3))
        try:
            seq = pub1()
            wait_until(lambda: (n := d2.neighbours.get(1, d2.now())) and n.state.seq >= seq, 5, 0.02)
            time.sleep(0.3)
            assert d2.density is None
            assert d2.neighbours.get(3, d2.now()) is None
            assert 3 not in d2.neighbours.alive_ids() and 1 in d2.neighbours.alive_ids()
            assert d2.drops.total() == 0  # refused by the router: nothing even arrived
        finally:
            tok.undeclare()
        # The operator's identity may put configuration and commands; drones may ack.
        with OperatorClient(cfg_for(pki, router, "operator"), sk) as op:
            d = op.publish_density(region=square(0, 0, 100), density={"gaussian": []}, origin=ORIGIN,
                                   baseline=1000.0)
            wait_until(lambda: d2.density is not None and d2.density.version == d.version, 5, 0.02)
            wait_until(lambda: d1.density is not None and d1.density.version == d.version, 5, 0.02)
    # The operator has gone; drone 2 restarts and is served the configuration by drone 1 through the
    # ACL (drones may declare a queryable and reply on config/**; what they serve is signed).
    with DroneMeshNode(cfg_for(pki, router, "drone-1"), 1, origin=ORIGIN) as d1b:
        wait_until(lambda: d1b.density is None, 0.1, 0.02)
        d1b.offer_config(dk, sign(DensityConfig(boot_id=d.boot_id, seq=d.seq + 1, t=d1b.now(),
                                                region=square(0, 0, 100), density={}, origin=ORIGIN,
                                                baseline=1000.0), dk, sk))
        with DroneMeshNode(cfg_for(pki, router, "drone-2"), 2, origin=ORIGIN) as late:
            wait_until(lambda: late.density is not None, 5, 0.02)
            assert late.density is not None and late.density.seq == d.seq + 1
