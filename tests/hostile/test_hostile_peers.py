"""Hostile peers end to end, with every protection on: mTLS with a swarm CA, the router's ACL, operator
signatures, and MAVLink 2 signing between the companion and its vehicle. Certificates are made in the test.

* a process without a swarm certificate cannot even join, so it injects nothing;
* a process holding drone 2's certificate cannot impersonate another drone, put operator configuration or
  commands (even genuinely signed ones), and a forged configuration it serves to a joining drone is
  refused by signature;
* an unsigned (or wrongly signed) MAVLink process sending commands to the vehicle's port moves nothing and
  does not take the vehicle's telemetry away from the companion.
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path
from typing import Any

import pytest

from mesh import keys
from mesh.acl import swarm_acl
from mesh.config import MeshConfig, TlsConfig, open_session
from mesh.messages import Command, DensityConfig, encode
from mesh.signing import generate_keypair, load_private_key, sign
from tests.harness import wait_until
from tests.hostile.stack import ORIGIN, REGION, SWARM, Stack, running_stack, start_covering, write_mavlink_key
from tests.mesh.certs import make_ca, make_cert, openssl_available
from tests.mesh.helpers import state

pytestmark = [pytest.mark.timeout(240),
              pytest.mark.skipif(not openssl_available(), reason="openssl not installed")]


def _pki(d: Path) -> Path:
    make_ca(d, "swarm-ca")
    make_ca(d, "rogue-ca")
    for cn in ("router", "operator", "drone-1", "drone-2"):
        make_cert(d, cn, "swarm-ca")
    make_cert(d, "drone-1", "rogue-ca", file="rogue-drone-1")  # drone 1's name, another CA
    (d / "acl.json").write_text(json.dumps(swarm_acl([1, 2])))
    generate_keypair(d / "op")
    generate_keypair(d / "rogue-op")  # a key that is not the operator's
    return d


def _cfg(pki: Path, endpoint: str, name: str | None, ca: str = "swarm-ca") -> MeshConfig:
    tls = TlsConfig(ca=str(pki / f"{ca}.pem"), cert=str(pki / f"{name}.pem") if name else None,
                    key=str(pki / f"{name}.key") if name else None)
    return MeshConfig(swarm=SWARM, mode="client", connect=(endpoint,), tls=tls, lease_ms=1000)


def _forged_density(sk: Any, epoch: int, t: float) -> bytes:
    msg = DensityConfig(boot_id=epoch, seq=1, t=t, region=REGION, origin=ORIGIN, baseline=1000.0,
                        density={"gaussian": [{"weight": 1.0, "center": [-150.0, 0.0], "scale": [20.0, 20.0]}]})
    return sign(msg, keys.density_key(SWARM), sk)


def _joins(cfg: MeshConfig) -> bool:
    import zenoh

    try:
        with open_session(cfg) as s:
            wait_until(lambda: list(s.info.routers_zid()), 1.5, message="a router")
            return True
    except (zenoh.ZError, AssertionError):  # refused, or no router within 1.5 s
        return False


def _app_events(stack: Stack) -> list[dict[str, Any]]:
    return [e for e in stack.records("event") if e["event"] in ("command", "map", "view_angle", "map_refused")]


def _drops(stack: Stack) -> dict[str, int]:
    recs = stack.records("stats")
    return dict(recs[-1]["drops"]) if recs else {}


def test_hostile_peers_cannot_steer_the_drone_or_its_vehicle(tmp_path: Path) -> None:

    from companion.sim.procs import free_udp_block
    from sitl_mock.control import ControlClient

    pki = _pki(tmp_path)
    mav_key = write_mavlink_key(tmp_path / "mavlink.key")
    rogue_sk = load_private_key(pki / "rogue-op.key")
    op_sk = load_private_key(pki / "op.key")
    sessions: list[Any] = []

    def plant_rogue_drone(endpoint: str) -> None:
        """Drone 2's genuine certificate, serving a configuration it signed itself (as if relayed)."""
        s = open_session(_cfg(pki, endpoint, "drone-2"))
        sessions.append(s)
        forged = _forged_density(rogue_sk, int(time.time()) + 10_000, time.time())

        def reply(query: Any) -> None:
            query.reply(keys.density_key(SWARM), forged)

        sessions.append(s.declare_queryable(f"{keys.swarm_root(SWARM)}/config/**", reply))

    local = free_udp_block(1)
    try:
        with running_stack(tmp_path / "run", pki=pki, mavlink_key=mav_key, before_companion=plant_rogue_drone,
                           vehicle_local_port=local) as stack:
            good = start_covering(stack)
            # the companion's start-up fetch met drone 2's forged configuration and refused it by signature
            wait_until(lambda: _drops(stack).get("bad_signature", 0) >= 1, 40, 0.2, message=lambda: _drops(stack))
            sessions.pop().undeclare()  # stop serving it, so the 30 s refresh cannot count it again below
            before = _app_events(stack)
            drops_before = _drops(stack)

            # 1. no certificate, or one from another CA: cannot join at all
            assert not _joins(_cfg(pki, stack.endpoint, None))
            assert not _joins(_cfg(pki, stack.endpoint, "rogue-drone-1"))
            assert not _joins(MeshConfig(swarm=SWARM, mode="client",
                                         connect=(stack.endpoint.replace("tls/", "tcp/"),)))

            # 2. drone 2's certificate: its puts outside drone/2/** never arrive
            s2 = sessions[0]
            now = time.time()
            st3 = state(drone_id=3, boot_id=1, seq=1, t=now, x=5.0, y=0.0, z=12.0)  # 5 m away: would matter
            s2.put(keys.state_key(SWARM, 3), encode(st3))
            s2.put(keys.state_key(SWARM, 1), encode(dataclasses.replace(st3, drone_id=1)))
            tok = s2.liveliness().declare_token(keys.alive_key(SWARM, 3))
            s2.put(keys.density_key(SWARM), _forged_density(rogue_sk, int(now) + 20_000, now))
            s2.put(keys.density_key(SWARM), _forged_density(op_sk, int(now) + 30_000, now))  # even genuine
            for target in (1, "all"):
                ck = keys.cmd_key(SWARM, target)
                s2.put(ck, sign(Command(boot_id=int(now) + 40_000, seq=1, t=now, command_id=99, action="land",
                                        target=target), ck, rogue_sk))
                s2.put(ck, sign(Command(boot_id=int(now) + 50_000, seq=1, t=now, command_id=98, action="land",
                                        target=target), ck, op_sk))
            time.sleep(3.0)
            tok.undeclare()
            assert _app_events(stack) == before  # no command, map or view angle reached the application
            after = _drops(stack)
            assert sum(after.values()) == sum(drops_before.values()), (drops_before, after)  # nothing arrived
            ticks = stack.records("tick")
            assert all(n[0] not in (2, 3) for t in ticks for n in t["neighbours"])
            status = stack.status()
            assert status is not None and status.mode == "coverage" and status.config_version == good.version

            # 3. MAVLink: unsigned and wrongly signed senders on the vehicle's port
            with ControlClient(stack.control_port) as cc:
                t0 = cc.truth(0)
                assert t0["behaviour"] == "offboard" and t0["armed"]
                remote0 = t0["links"][0]["remote"]
                moved = _inject_mavlink(local, cc)
                t1 = cc.truth(0)
                link = t1["links"][0]
                assert link["rx_unsigned_rejected"] > t0["links"][0]["rx_unsigned_rejected"]
                assert link["rx_badsig_rejected"] > t0["links"][0]["rx_badsig_rejected"]
                assert link["remote"] == remote0  # telemetry still goes to the companion
                assert t1["behaviour"] == "offboard" and t1["armed"] and t1["mode"] == t0["mode"]
                assert moved < 1.0, moved  # the injected 5 m/s north never took effect
            st_ = stack.status()
            assert st_ is not None and st_.mode == "coverage"
            assert st_.link["mavlink_age_s"] < 3.0 and st_.link["connected"] == 1.0
            assert stack.companion.alive()
    finally:
        for obj in reversed(sessions[1:]):
            obj.undeclare()
        if sessions:
            sessions[0].close()


class _Sender:
    """A MAVLink 2 sender on a plain UDP socket (optionally signing with ``key``: not the vehicle's)."""

    def __init__(self, port: int, sysid: int, compid: int, key: bytes | None) -> None:
        import socket

        from pymavlink.dialects.v20 import common as mav

        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.addr = ("127.0.0.1", port)
        self.mav = mav.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        if key is not None:
            self.mav.signing.secret_key = key
            self.mav.signing.sign_outgoing = True
            self.mav.signing.link_id = 0
            self.mav.signing.timestamp = int((time.time() - 1420070400) * 100_000)

    def send(self, msg: Any) -> None:
        self.sock.sendto(msg.pack(self.mav), self.addr)


def _inject_mavlink(vehicle_port: int, cc: Any) -> float:
    """For ~2 s send an unsigned and a wrongly signed stream (fly north at 5 m/s, land, disarm) to the
    vehicle's own port; returns the largest northward velocity seen (m/s)."""
    from pymavlink.dialects.v20 import common as mav

    senders = [_Sender(vehicle_port, 255, 190, None), _Sender(vehicle_port, 1, 191, bytes(range(32)))]
    worst = 0.0
    try:
        deadline = time.monotonic() + 2.0
        while time.monotonic() < deadline:
            for s in senders:
                s.send(mav.MAVLink_set_position_target_local_ned_message(
                    0, 1, 1, mav.MAV_FRAME_LOCAL_NED, 0b0000_1101_1100_0111, 0, 0, 0, 5.0, 0, 0, 0, 0, 0, 0, 0))
                s.send(mav.MAVLink_command_long_message(1, 1, mav.MAV_CMD_NAV_LAND, 0, 0, 0, 0, 0, 0, 0, 0))
                s.send(mav.MAVLink_command_long_message(1, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 21196,
                                                        0, 0, 0, 0, 0))
            worst = max(worst, float(cc.truth(0)["vy"]))
            time.sleep(0.1)
    finally:
        for s in senders:
            s.sock.close()
    return worst
