"""Real Zenoh sessions on loopback in the router + clients topology `ptzcov sim` uses.

Restart and replay, liveliness of a killed process, late joiner after the operator exited,
commands and acks, forged and replayed operator messages.
"""

from __future__ import annotations

import json
import math
import signal
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import msgpack
import pytest
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey

from mesh import keys
from mesh.config import MeshConfig, open_session
from mesh.events import CommandReceived, ConfigChanged
from mesh.messages import Command, DensityConfig, ViewAngleConfig, encode
from mesh.node import DroneMeshNode
from mesh.operator import CommandResult, OperatorClient
from mesh.signing import generate_keypair, load_private_key, sign
from tests.harness import ChildProcess, running, wait_until
from tests.mesh.helpers import DRONE_PROC, ORIGIN, free_port, square, start_router, state

pytestmark = pytest.mark.timeout(90)
LEASE_MS = 1000
_swarm_n = [0]


@pytest.fixture(scope="module")
def router() -> Iterator[str]:
    ep = f"tcp/127.0.0.1:{free_port()}"
    with running() as kids:
        start_router(kids, ep, "--lease-ms", str(LEASE_MS))
        yield ep


@pytest.fixture(scope="module")
def opkey(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    return generate_keypair(tmp_path_factory.mktemp("op") / "operator")


def client_cfg(router: str, swarm: str, pub: Path | None = None) -> MeshConfig:
    return MeshConfig(swarm=swarm, mode="client", connect=(router,), lease_ms=LEASE_MS,
                      operator_public_key=str(pub) if pub else None)


def new_swarm() -> str:
    _swarm_n[0] += 1
    return f"t{_swarm_n[0]}x{int(time.time() * 1000) % 100000}"


def test_restart_accepted_replay_and_invalid_dropped(router: str) -> None:
    sw = new_swarm()
    with DroneMeshNode(client_cfg(router, sw), 1, origin=ORIGIN) as node, \
            open_session(client_cfg(router, sw)) as raw:
        wait_until(lambda: raw.info.routers_zid(), 5, 0.02)
        time.sleep(0.3)  # let the node's subscription reach the router
        t = node.now()
        k5 = keys.state_key(sw, 5)
        fp = square(0, 0, 10)
        for seq in (1, 2, 3):
            raw.put(k5, encode(state(5, boot_id=111, seq=seq, t=t, footprint=fp)))
        raw.put(k5, encode(state(5, boot_id=111, seq=2, t=t)))  # replay
        raw.put(k5, encode(state(5, boot_id=222, seq=1, t=t + 0.01)))  # restart: new boot
        raw.put(k5, encode(state(5, boot_id=111, seq=4, t=t + 0.02)))  # the old boot again
        raw.put(keys.state_key(sw, 6), encode(state(5, boot_id=1, seq=1, t=t)))  # id != key
        raw.put(k5, b"\x93garbage")
        nan = state(5, boot_id=222, seq=9, t=t).to_wire()
        nan["pos"][0] = math.nan
        raw.put(k5, msgpack.packb(nan))
        raw.put(k5, encode(state(5, boot_id=222, seq=10, t=t + 60)))  # from the future
        raw.put(k5, encode(state(5, boot_id=222, seq=2, t=t + 0.03)))  # marker: last, valid
        # the marker (boot 222, seq 2), not boot 111's seq 2 on its way to seq 3: a drain may come in between
        wait_until(lambda: (n := node.neighbours.get(5, node.now())) and (n.state.boot_id, n.state.seq) == (222, 2),
                   5, 0.02, message=lambda: node.drops.snapshot())
        n = node.neighbours.get(5, node.now())
        assert n is not None and n.state.boot_id == 222
        assert node.drops.snapshot() == {"replay": 1, "old_boot": 1, "key_mismatch": 1, "malformed": 1,
                                         "non_finite": 1, "future_timestamp": 1}


def test_polled_states_wait_in_zenoh_until_drained_then_pass_the_same_checks(router: str) -> None:
    """``poll_states`` (the companion's mode): no callback thread; the tick's ``drain_states`` validates."""
    sw = new_swarm()
    with DroneMeshNode(client_cfg(router, sw), 1, origin=ORIGIN, poll_states=True) as node, \
            open_session(client_cfg(router, sw)) as raw:
        wait_until(lambda: raw.info.routers_zid(), 5, 0.02)
        time.sleep(0.3)  # let the node's subscription reach the router
        t = node.now()
        k5 = keys.state_key(sw, 5)
        for seq in (1, 2, 3):
            raw.put(k5, encode(state(5, boot_id=111, seq=seq, t=t)))
        raw.put(k5, encode(state(5, boot_id=111, seq=2, t=t)))  # replay
        raw.put(k5, b"\x93garbage")
        raw.put(keys.state_key(sw, 6), encode(state(6, boot_id=5, seq=1, t=t, footprint=square(40, 0, 5))))
        time.sleep(0.5)
        assert node.neighbours.all(node.now()) == [] and node.drops.total() == 0  # nothing taken yet
        taken: list[int] = []
        def drained_both() -> bool:
            taken.append(node.drain_states())
            return len(node.neighbours.all(node.now())) == 2

        wait_until(drained_both, 5, 0.02)
        assert sum(taken) == 6
        n5 = node.neighbours.get(5, node.now())
        assert n5 is not None and n5.state.seq == 3
        assert node.drops.snapshot() == {"replay": 1, "malformed": 1}
        assert node.drain_states() == 0  # drained: nothing left


def test_killed_process_leaves_coverage_within_lease_but_stays_in_avoidance(router: str) -> None:
    sw = new_swarm()
    cfg = client_cfg(router, sw)
    own_fp = square(0, 0, 10)
    with running() as kids, DroneMeshNode(cfg, 1, origin=ORIGIN) as node:
        kid = ChildProcess([sys.executable, str(DRONE_PROC), "--id", "2", "--config", json.dumps(cfg.to_dict()),
                     "--x", "15", "--half", "10"])
        kids.append(kid)

        def covered() -> bool:
            return [n.drone_id for n in node.neighbours.coverage_neighbours(own_fp, node.now())] == [2]

        wait_until(covered, 15, 0.02, message=lambda: kid.tail())
        kid.proc.send_signal(signal.SIGKILL)
        t_kill = time.monotonic()
        wait_until(lambda: not covered(), LEASE_MS / 1000 + 1.0, 0.02)
        gone_after = time.monotonic() - t_kill
        assert gone_after <= LEASE_MS / 1000 + 0.5
        av = node.neighbours.avoidance_neighbours((0, 0, 40), 35.0, node.now())
        assert [n.drone_id for n in av] == [2]
        r0 = av[0].uncertainty_m
        time.sleep(0.3)
        r1 = node.neighbours.avoidance_neighbours((0, 0, 40), 35.0, node.now())[0].uncertainty_m
        assert r1 > r0  # grows with speed limit x time while it is silent


OPERATOR_SCRIPT = """
import json, sys
from mesh import MeshConfig, OperatorClient, load_private_key
cfg = MeshConfig.from_dict(json.loads(sys.argv[1]))
with OperatorClient(cfg, load_private_key(sys.argv[2])) as op:
    d = op.publish_density(region=[[-200, -200], [200, -200], [200, 200], [-200, 200]],
                           density={"gaussian": [{"weight": 1.0, "center": [0, 20], "scale": [20, 40]}]},
                           origin=[47.397742, 8.545594, 488.0], baseline=1000.0, aoi_threshold=0.37)
    op.set_view_angle(2, yaw=1.5)
    print(json.dumps(list(d.version)), flush=True)
"""


def _acker(node: DroneMeshNode, stop: threading.Event, seen: list[Command]) -> None:
    while not stop.is_set():
        for ev in node.events.drain():
            if isinstance(ev, CommandReceived):
                seen.append(ev.command)
                node.ack(ev.command, accepted=True, detail=ev.command.action)
        time.sleep(0.01)


def test_late_joiner_gets_config_after_operator_exited_and_commands_are_acked(
        router: str, opkey: tuple[Path, Path]) -> None:
    sw = new_swarm()
    cfg = client_cfg(router, sw, opkey[1])
    with DroneMeshNode(cfg, 1, origin=ORIGIN) as n1:
        time.sleep(0.3)
        op = ChildProcess([sys.executable, "-c", OPERATOR_SCRIPT, json.dumps(cfg.to_dict()), str(opkey[0])])
        try:
            version = tuple(json.loads(op.wait_for(lambda s: s.startswith("["), 20)))
            assert op.proc.wait(20) == 0
        finally:
            op.stop()
        wait_until(lambda: n1.density is not None, 5, 0.02)
        assert n1.density is not None and n1.density.version == version
        assert any(isinstance(e, ConfigChanged) for e in n1.events.drain())
        # The operator has exited; drone 2 joins now and gets both configurations from drone 1.
        with DroneMeshNode(cfg, 2, origin=ORIGIN) as n2:
            wait_until(lambda: n2.density is not None and n2.view_angle is not None, 5, 0.02)
            assert n2.density is not None and n2.density.version == version
            assert n2.view_angle is not None and n2.view_angle.yaw == 1.5
            assert n2.density.density == n1.density.density
            # Commands: each drone gets it once and acks; the operator collects the acks.
            stop = threading.Event()
            seen1: list[Command] = []
            seen2: list[Command] = []
            threads = [threading.Thread(target=_acker, args=(n, stop, s))
                       for n, s in ((n1, seen1), (n2, seen2))]
            for th in threads:
                th.start()
            try:
                with OperatorClient(cfg, load_private_key(opkey[0])) as opc:
                    assert opc.epoch > version[0]  # raised above the epoch the swarm holds
                    wait_until(lambda: opc.alive_ids() == {1, 2}, 5, 0.02)
                    res = opc.command("hold", "all", timeout_s=5)
                    assert res.missing == set() and res.all_accepted, res
                    assert {a.detail for a in res.acks.values()} == {"hold"}
                    res2 = opc.command("land", 2, timeout_s=5)
                    assert set(res2.acks) == {2} and not res2.missing
                    views = opc.swarm_status(wait_s=0.3)
                    assert set(views) == {1, 2} and all(v.alive for v in views.values())
            finally:
                stop.set()
                for th in threads:
                    th.join(5)
            assert [c.action for c in seen1] == ["hold"]
            assert [c.action for c in seen2] == ["hold", "land"]


def test_forged_and_replayed_operator_messages_relayed_by_a_drone_are_rejected(
        router: str, opkey: tuple[Path, Path]) -> None:
    sw = new_swarm()
    cfg = client_cfg(router, sw, opkey[1])
    sk = load_private_key(opkey[0])
    dk = keys.density_key(sw)

    def dens(seq: int, origin: tuple[float, float, float] = ORIGIN) -> DensityConfig:
        return DensityConfig(boot_id=50, seq=seq, t=t, region=square(0, 0, 100), density={"gaussian": []},
                             origin=origin, baseline=1000.0)

    with DroneMeshNode(cfg, 1, origin=ORIGIN) as node, open_session(client_cfg(router, sw)) as relay:
        wait_until(lambda: relay.info.routers_zid(), 5, 0.02)
        time.sleep(0.3)
        t = node.now()
        v1, v2 = sign(dens(1), dk, sk), sign(dens(2), dk, sk)
        relay.put(dk, v1)
        relay.put(dk, v2)
        wait_until(lambda: node.density is not None and node.density.seq == 2, 5, 0.02)
        drone_key = Ed25519PrivateKey.generate()  # a relaying drone's own key: cannot forge
        env = msgpack.unpackb(v2)
        body = msgpack.unpackb(env["b"])
        body["seq"] = 99
        attacks = [
            v1,  # replay of an older configuration
            v2,  # replay of the current one (ignored, not counted)
            sign(dens(3), dk, drone_key),  # forged
            msgpack.packb({**env, "b": msgpack.packb(body)}),  # tampered version under a valid signature
            sign(dens(4, origin=(0.0, 0.0, 0.0)), dk, sk),  # genuine but for another frame origin
        ]
        for a in attacks:
            relay.put(dk, a)
        va2 = sign(ViewAngleConfig(boot_id=50, seq=5, t=t, drone_id=2, yaw=1.0),
                   keys.view_angle_key(sw, 2), sk)
        relay.put(keys.view_angle_key(sw, 1), va2)  # moved to drone 1's key
        good_cmd = Command(boot_id=50, seq=6, t=t, command_id=1, action="hold", target="all")
        old_cmd = Command(boot_id=50, seq=7, t=t - 3600, command_id=2, action="land", target="all")
        ck = keys.cmd_key(sw, "all")
        relay.put(ck, sign(good_cmd, ck, sk))
        wait_until(lambda: any(isinstance(e, CommandReceived) for e in node.events.drain()), 5, 0.02)
        relay.put(ck, sign(good_cmd, ck, sk))  # replayed command: no second delivery
        relay.put(ck, sign(old_cmd, ck, sk))  # genuine but old: refused
        relay.put(keys.cmd_key(sw, 1), sign(good_cmd, ck, sk))  # "all" signature moved to cmd/1
        marker = sign(dens(8), dk, sk)
        relay.put(dk, marker)
        wait_until(lambda: node.density is not None and node.density.seq == 8, 5, 0.02)
        time.sleep(0.1)
        assert node.drops.snapshot() == {"stale_version": 2, "bad_signature": 4, "origin_mismatch": 1,
                                         "stale_command": 1}
        assert not any(isinstance(e, CommandReceived) for e in node.events.drain())
        assert node.view_angle is None


def test_peer_full_mesh_for_small_swarms() -> None:
    """Three peers, each connecting only to the first: gossip completes the mesh (peers do not relay)."""
    sw = new_swarm()
    ports = [free_port() for _ in range(3)]
    cfgs = [MeshConfig(swarm=sw, mode="peer", listen=(f"tcp/127.0.0.1:{p}",), lease_ms=LEASE_MS,
                       connect=() if i == 0 else (f"tcp/127.0.0.1:{ports[0]}",)) for i, p in enumerate(ports)]
    fps = [square(20.0 * i, 0, 12) for i in range(3)]
    with DroneMeshNode(cfgs[0], 1, origin=ORIGIN) as a, DroneMeshNode(cfgs[1], 2, origin=ORIGIN) as b, \
            DroneMeshNode(cfgs[2], 3, origin=ORIGIN) as c:
        nodes = [a, b, c]

        def all_see_all() -> bool:
            for i, n in enumerate(nodes):
                n.publish_state(x=20.0 * i, y=0, z=40, yaw=0, pan=0, tilt=0, focal_mm=8, vx=0, vy=0, vz=0,
                                speed_limit_m_s=5, footprint=fps[i], camera=state().camera, force=True)
            return all({x.drone_id for x in n.neighbours.all(n.now())} == {1, 2, 3} - {n.drone_id}
                       for n in nodes)

        wait_until(all_see_all, 10, 0.1)
        assert len(b.session.info.peers_zid()) == 2 and len(c.session.info.peers_zid()) == 2
        # Only adjacent footprints overlap: 1-2 and 2-3.
        assert [x.drone_id for x in c.neighbours.coverage_neighbours(fps[2], c.now())] == [2]


def test_two_operators_commanding_at_once_each_collect_only_their_own_drones_acks(
        router: str, opkey: tuple[Path, Path]) -> None:
    """The CLI's ``land --drone 1`` and ``rtl --drone 2`` run side by side. Acks are matched by command id,
    so even if both operators picked the same id, neither may count the other's drone (CI once saw the rtl's
    ack in the land's table)."""
    sw = new_swarm()
    cfg = client_cfg(router, sw, opkey[1])
    sk = load_private_key(opkey[0])
    stop = threading.Event()
    with DroneMeshNode(cfg, 1, origin=ORIGIN) as n1, DroneMeshNode(cfg, 2, origin=ORIGIN) as n2, \
            OperatorClient(cfg, sk) as op_a, OperatorClient(cfg, sk) as op_b:
        assert op_a._next_cid != op_b._next_cid  # two clients opened together start apart
        op_b._next_cid = op_a._next_cid  # the worst case: the same id for both commands
        seen: tuple[list[Command], list[Command]] = ([], [])
        threads = [threading.Thread(target=_acker, args=(n, stop, s)) for n, s in zip((n1, n2), seen, strict=True)]
        for th in threads:
            th.start()
        try:
            wait_until(lambda: op_a.alive_ids() == {1, 2} and op_b.alive_ids() == {1, 2}, 5, 0.02)
            results: dict[str, CommandResult] = {}

            def send(op: OperatorClient, action: str, drone: int) -> None:
                results[action] = op.command(action, drone, timeout_s=5)

            runs = [threading.Thread(target=send, args=(op_a, "land", 1)),
                    threading.Thread(target=send, args=(op_b, "rtl", 2))]
            for th in runs:
                th.start()
            for th in runs:
                th.join(10)
        finally:
            stop.set()
            for th in threads:
                th.join(5)
        land, rtl = results["land"], results["rtl"]
        assert land.command.command_id == rtl.command.command_id
        assert set(land.acks) == {1} and land.acks[1].detail == "land", land
        assert set(rtl.acks) == {2} and rtl.acks[2].detail == "rtl", rtl
        assert op_a.drops["not_for_us"] >= 1 and op_b.drops["not_for_us"] >= 1
    assert [c.action for c in seen[0]] == ["land"] and [c.action for c in seen[1]] == ["rtl"]
