"""Signatures, sequence tracking, the neighbour table, configuration — no network."""

from __future__ import annotations

from typing import Any

import msgpack
import pytest
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import Polygon

from mesh import keys
from mesh.config import MeshConfig
from mesh.messages import Command, InvalidMessage, ViewAngleConfig
from mesh.neighbours import NeighbourTable
from mesh.signing import generate_keypair, load_private_key, load_public_key, sign, verify
from mesh.validate import SequenceTracker
from tests.mesh.helpers import square, state

SK = Ed25519PrivateKey.generate()
PK = SK.public_key()


def cmd(seq: int = 1) -> Command:
    return Command(boot_id=100, seq=seq, t=1e9, command_id=seq, action="hold", target="all")


def test_signature_accepts_only_the_operators_untampered_message_on_its_key() -> None:
    key = keys.cmd_key("s", "all")
    data = sign(cmd(), key, SK)
    assert verify(data, key, "cmd", [PK]) == cmd()
    reasons = []
    forged = sign(cmd(), key, Ed25519PrivateKey.generate())  # a drone's own key
    env = msgpack.unpackb(data)
    body = msgpack.unpackb(env["b"])
    body["act"] = "land"
    tampered = msgpack.packb({**env, "b": msgpack.packb(body)})
    unsigned = msgpack.packb(cmd().to_wire())
    for bad, k in ((forged, key), (tampered, key), (unsigned, key), (data, keys.cmd_key("s", 3)),
                   (data, keys.cmd_key("other", "all"))):
        with pytest.raises(InvalidMessage) as ei:
            verify(bad, k, "cmd", [PK])
        reasons.append(ei.value.reason)
    assert reasons == ["bad_signature"] * 5
    with pytest.raises(InvalidMessage):
        verify(data, key, "cmd", [])  # no trusted key configured: nothing is accepted


def test_view_angle_signed_for_one_drone_cannot_be_moved_to_another() -> None:
    v = ViewAngleConfig(boot_id=1, seq=1, t=1e9, drone_id=1, yaw=1.0)
    data = sign(v, keys.view_angle_key("s", 1), SK)
    with pytest.raises(InvalidMessage, match="bad_signature"):
        verify(data, keys.view_angle_key("s", 2), "view_angle", [PK])


def test_a_configuration_held_byte_for_byte_is_not_verified_again(monkeypatch: pytest.MonkeyPatch) -> None:
    """Every holder answers the periodic refresh query with what it holds: the bytes already held are
    not verified again (a signature check each, per holder, per refresh), anything else still is."""
    from mesh import node as node_module
    from mesh.node import DroneMeshNode

    n = DroneMeshNode(MeshConfig(swarm="s"), 1, origin=(0.0, 0.0, 0.0), operator_keys=[PK])
    monkeypatch.setattr(n, "now", lambda: 2e9)
    calls = []
    real_verify = node_module.verify
    def counting_verify(*a: Any, **k: Any) -> Any:
        calls.append(1)
        return real_verify(*a, **k)

    monkeypatch.setattr(node_module, "verify", counting_verify)
    key = keys.view_angle_key("s", 1)
    first = sign(ViewAngleConfig(boot_id=1, seq=1, t=1e9, drone_id=1, yaw=1.0), key, SK)
    assert n.offer_config(key, first) is None and len(calls) == 1
    assert n.offer_config(key, first) == "duplicate" and len(calls) == 1
    tampered = first[:-1] + bytes([first[-1] ^ 1])
    assert n.offer_config(key, tampered) == "bad_signature" and len(calls) == 2
    newer = sign(ViewAngleConfig(boot_id=1, seq=2, t=1e9, drone_id=1, yaw=2.0), key, SK)
    assert n.offer_config(key, newer) is None and len(calls) == 3
    assert n.offer_config(key, first) == "stale_version" and len(calls) == 4  # no longer what is held


def test_configuration_refreshes_of_drones_started_together_do_not_fall_in_step() -> None:
    """Each refresh query is answered by every holder: in-step refreshes would be N² replies at once."""
    from mesh.node import DroneMeshNode

    nodes = [DroneMeshNode(MeshConfig(swarm="s"), i, origin=(0.0, 0.0, 0.0), config_refresh_s=30.0)
             for i in range(1, 9)]
    delays = [n.refresh_delay_s() for n in nodes]
    assert all(15.0 <= d < 45.0 for d in delays)
    assert max(delays) - min(delays) > 5.0  # spread (8 draws all within 5 s: probability < 1e-4)
    again = nodes[0].refresh_delay_s()
    assert 15.0 <= again < 45.0 and again != delays[0]  # and a node does not repeat one period


def test_keygen_files_load(tmp_path: object) -> None:
    k, p = generate_keypair(f"{tmp_path}/op")
    sk = load_private_key(k)
    pk = load_public_key(p)
    data = sign(cmd(), "ptzcov/s/cmd/all", sk)
    assert verify(data, "ptzcov/s/cmd/all", "cmd", [pk]).seq == 1
    assert oct(k.stat().st_mode & 0o777) == "0o600"


def test_sequence_tracker_restart_and_replay() -> None:
    tr = SequenceTracker()
    assert tr.check(1, boot_id=10, seq=1, t=100.0) is None
    assert tr.check(1, 10, 2, 100.1) is None
    assert tr.check(1, 10, 2, 100.1) == "replay"
    assert tr.check(1, 10, 1, 100.2) == "replay"
    assert tr.check(1, 20, 1, 101.0) is None  # restarted: new boot id accepted at seq 1
    assert tr.check(1, 10, 3, 101.1) == "old_boot"  # the previous boot cannot come back
    assert tr.check(1, 30, 1, 50.0) == "old_boot"  # a "new" boot older than what we hold
    assert tr.check(2, 10, 1, 100.0) is None  # senders are independent


def test_keys_round_trip_and_refuse() -> None:
    assert keys.parse_key(keys.state_key("a-1", 7)) == keys.ParsedKey("a-1", "state", 7)
    assert keys.parse_key(keys.view_angle_key("a", 3)) == keys.ParsedKey("a", "view_angle", 3)
    assert keys.parse_key(keys.cmd_key("a", "all")) == keys.ParsedKey("a", "cmd", None)
    for bad in ("ptzcov/a/drone/0/state", "ptzcov/a/drone/99999/state", "ptzcov/a b/drone/1/state",
                "ptzcov/a/drone/1/state/x", "other/a/drone/1/state", "ptzcov/a/drone/01/state"):
        assert keys.parse_key(bad) is None, bad
    with pytest.raises(ValueError):
        keys.state_key("bad/swarm", 1)


def test_neighbour_table_coverage_avoidance_and_loss() -> None:
    tb = NeighbourTable(own_id=1, quiet_after_s=1.0, forget_after_s=10.0)
    own_fp = square(0, 0, 10)
    t0 = 1000.0
    tb.update(state(2, t=t0, x=15, footprint=square(15, 0, 10)), t0)  # overlaps
    tb.update(state(3, t=t0, x=100, footprint=square(100, 0, 10)), t0)  # far
    tb.update(state(1, t=t0), t0)  # our own id is never a neighbour
    for d in (2, 3):
        tb.set_alive(d, True)
    ids = lambda ns: [n.drone_id for n in ns]  # noqa: E731
    assert ids(tb.coverage_neighbours(own_fp, t0)) == [2]
    assert ids(tb.avoidance_neighbours((0, 0, 40), 50.0, t0)) == [2]
    assert ids(tb.avoidance_neighbours((0, 0, 40), 200.0, t0)) == [2, 3]
    # Token lost: out of coverage at once, still in avoidance.
    tb.set_alive(2, False)
    assert ids(tb.coverage_neighbours(own_fp, t0)) == []
    assert ids(tb.avoidance_neighbours((0, 0, 40), 50.0, t0)) == [2]
    tb.set_alive(2, True)
    # Quiet: out of coverage after quiet_after_s; avoidance radius grows with speed limit x age.
    later = t0 + 5.0
    assert tb.coverage_neighbours(own_fp, later) == []
    n3 = tb.get(3, later)
    assert n3 is not None and n3.uncertainty_m == pytest.approx(25.0)
    assert ids(tb.avoidance_neighbours((0, 0, 40), 80.0, later)) == [2, 3]  # 100 - 25 <= 80
    assert ids(tb.avoidance_neighbours((0, 0, 40), 70.0, later)) == [2]
    # Heard again: back in coverage.
    tb.update(state(2, seq=2, t=later, x=15, footprint=square(15, 0, 10)), later)
    assert ids(tb.coverage_neighbours(own_fp, later)) == [2]
    # Forgotten after forget_after_s.
    assert tb.prune(t0 + 11.0) == [3]


def test_neighbour_footprint_relevance_grows_with_age() -> None:
    tb = NeighbourTable(own_id=1, quiet_after_s=2.0)
    tb.update(state(2, t=0.0 + 1000, footprint=square(25, 0, 10), speed_limit_m_s=5.0), 1000.0)
    tb.set_alive(2, True)
    own = square(0, 0, 10)  # 5 m gap between footprints
    assert tb.coverage_neighbours(own, 1000.0) == []
    assert [n.drone_id for n in tb.coverage_neighbours(own, 1001.5)] == [2]  # could have moved 7.5 m


def test_coverage_neighbours_go_to_the_controller_without_a_polygon() -> None:
    """The controller decides the overlap from the camera: no shapely polygon is built for a neighbour
    on the way (≈ 35 µs each); one known only for avoidance gets an empty footprint, which excludes it."""
    from companion.node.tick import mesh_to_controller_neighbour

    tb = NeighbourTable(own_id=1, quiet_after_s=2.0)
    tb.update(state(2, t=1000.0, footprint=square(15, 0, 10)), 1000.0)
    tb.set_alive(2, True)
    (n,) = tb.coverage_neighbours(square(0, 0, 10), 1000.0)
    assert mesh_to_controller_neighbour(n, True).footprint is None
    avoided = mesh_to_controller_neighbour(n, False).footprint
    assert avoided is not None and avoided.is_empty  # avoidance only


def _convex_ring(cx: float, cy: float, half_l: float, half_w: float, turn: float, skew: float,
                 clockwise: bool) -> list[tuple[float, float]]:
    """A rotated, skewed quadrilateral (a camera footprint's shape), in either orientation."""
    import math

    c, s_ = math.cos(turn), math.sin(turn)
    corners = [(-half_l, -half_w), (half_l + skew, -half_w), (half_l, half_w), (-half_l - skew, half_w)]
    ring = [(cx + c * x - s_ * y, cy + s_ * x + c * y) for x, y in corners]
    return ring[::-1] if clockwise else ring


ring_args = st.tuples(st.floats(-60, 60), st.floats(-60, 60), st.floats(1, 30), st.floats(1, 30),
                      st.floats(0, 6.3), st.floats(0, 0.9), st.booleans())


@settings(max_examples=400, deadline=None)
@given(ring_args, ring_args, st.floats(0, 20))
def test_convex_within_agrees_with_the_shapely_distance(
    a_args: tuple[float, float, float, float, float, float, bool],
    b_args: tuple[float, float, float, float, float, float, bool], reach: float,
) -> None:
    """The plain-float overlap test of two convex footprints gives shapely's answer, up to 1e-9 m."""
    from mesh.neighbours import convex_within

    ax, ay, al, aw, at, ask, acw = a_args
    bx, by, bl, bw, bt, bsk, bcw = b_args
    a = _convex_ring(ax, ay, al, aw, at, ask * al, acw)
    b = _convex_ring(bx, by, bl, bw, bt, bsk * bl, bcw)
    distance = Polygon(a).distance(Polygon(b))
    got = convex_within(a, b, reach)
    if abs(distance - reach) > 1e-9:
        assert got == (distance <= reach), (distance, reach)


def test_coverage_neighbours_with_a_footprint_that_is_not_convex() -> None:
    """A valid non-convex footprint (an L) is tested with its exact shape, not a convex stand-in."""
    tb = NeighbourTable(own_id=1, quiet_after_s=5.0)
    ell = ((0.0, 0.0), (30.0, 0.0), (30.0, 10.0), (10.0, 10.0), (10.0, 30.0), (0.0, 30.0))
    tb.update(state(2, t=1000.0, footprint=ell), 1000.0)
    tb.set_alive(2, True)
    inside_the_notch = square(22, 22, 4)  # within the L's bounding box and convex hull, 8 m from the L
    assert tb.coverage_neighbours(inside_the_notch, 1000.0, margin_m=7.0) == []
    assert [n.drone_id for n in tb.coverage_neighbours(inside_the_notch, 1000.0, margin_m=8.5)] == [2]


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.floats(-200, 200), st.floats(-200, 200), st.floats(1, 30), st.floats(0, 3)),
                min_size=1, max_size=12),
       st.floats(0, 20))
def test_coverage_neighbours_box_prefilter_changes_nothing(
    nbrs: list[tuple[float, float, float, float]], margin: float
) -> None:
    """The bounding-box shortcut in ``coverage_neighbours`` only skips what the exact footprint distance
    would skip too (it is a lower bound)."""
    from shapely.geometry import Polygon

    t = 1000.0
    tb = NeighbourTable(own_id=1, quiet_after_s=5.0)
    own = square(0, 0, 12)
    for i, (x, y, half, age) in enumerate(nbrs, start=2):
        tb.update(state(i, t=t - age, x=x, y=y, footprint=square(x, y, half)), t)
        tb.set_alive(i, True)
    got = [n.drone_id for n in tb.coverage_neighbours(own, t, margin_m=margin)]
    want = [n.drone_id for n in tb.all(t) if n.fresh
            and Polygon(own).distance(Polygon(n.state.footprint)) <= margin + n.uncertainty_m]
    assert got == want


def test_parse_key_cache_returns_the_same_answers() -> None:
    long_key = "ptzcov/" + "a" * 32 + "/drone/1/state" + "/x" * 40
    for _ in range(2):
        assert keys.parse_key("ptzcov/alpha/drone/7/state") == keys.ParsedKey("alpha", "state", 7)
        assert keys.parse_key("ptzcov/alpha/drone/0/state") is None
        assert keys.parse_key(long_key) is None
    assert len(long_key) > keys.MAX_CACHED_KEY


def test_neighbour_table_is_bounded() -> None:
    tb = NeighbourTable(own_id=1, max_entries=3, quiet_after_s=1.0)
    for d in (2, 3, 4):
        assert tb.update(state(d, t=1000.0), 1000.0)
        tb.set_alive(d, True)
    assert not tb.update(state(5, t=1000.0), 1000.0)  # full of live, fresh neighbours
    tb.set_alive(3, False)
    assert tb.update(state(5, t=1000.0), 1000.0)  # evicts the lost one
    assert sorted(n.drone_id for n in tb.all(1000.0)) == [2, 4, 5]


def test_mesh_config_from_dict_and_zenoh() -> None:
    cfg = MeshConfig.from_dict({"swarm": "alpha", "mode": "client", "connect": ["tcp/127.0.0.1:7447"],
                                "lease_ms": 2000, "tls": {"ca": "ca.pem", "cert": "c.pem", "key": "k.pem"}})
    s = cfg.zenoh_settings()
    assert s["scouting/multicast/enabled"] is False
    assert s["transport/link/tls"]["enable_mtls"] is True
    assert s["transport/link/tx/lease"] == 2000
    assert MeshConfig.from_dict(cfg.to_dict()) == cfg
    cfg.replace(tls=None).to_zenoh_config()
    with pytest.raises(ValueError, match="unknown"):
        MeshConfig.from_dict({"swarm": "a", "bogus": 1})
    with pytest.raises(ValueError):
        MeshConfig(swarm="a/b")


def test_a_governed_companion_holds_as_many_more_states_between_drains_as_its_loop_may_slow() -> None:
    from mesh.node import DroneMeshNode

    cfg = MeshConfig(swarm="alpha")
    plain = DroneMeshNode(cfg, 1, origin=(47.0, 8.0, 400.0), poll_states=True)
    slowed = DroneMeshNode(cfg, 1, origin=(47.0, 8.0, 400.0), poll_states=True, drain_slowdown=5)
    assert plain.state_buffer == 8 * cfg.max_neighbours
    assert slowed.state_buffer == 5 * plain.state_buffer
    batched = DroneMeshNode(cfg.replace(state_batches=True), 1, origin=(47.0, 8.0, 400.0), poll_states=True,
                            drain_slowdown=5)
    assert batched.state_buffer == 16  # 1.6 s of batches: more than the slowest governed tick


def test_asyncio_sink_hands_events_to_the_loop_thread() -> None:
    import asyncio
    import threading

    from mesh.events import AsyncioSink, NeighbourAlive, QueueSink

    async def run() -> list[tuple[NeighbourAlive, bool]]:
        loop = asyncio.get_running_loop()
        got: list[tuple[NeighbourAlive, bool]] = []
        done = asyncio.Event()
        loop_thread = threading.get_ident()

        def cb(ev: object) -> None:
            assert isinstance(ev, NeighbourAlive)
            got.append((ev, threading.get_ident() == loop_thread))
            done.set()

        sink = AsyncioSink(loop, cb)
        th = threading.Thread(target=lambda: sink.put(NeighbourAlive(4, True)))  # as a Zenoh thread would
        th.start()
        th.join()
        await asyncio.wait_for(done.wait(), 5)
        return got

    assert asyncio.run(run()) == [(NeighbourAlive(4, True), True)]
    q = QueueSink(maxsize=1)
    assert q.put(NeighbourAlive(1, True)) and not q.put(NeighbourAlive(2, True))  # full: refused, never blocks
    assert q.drain() == [NeighbourAlive(1, True)]


def test_acl_policy_shape() -> None:
    from mesh.acl import parse_ids, swarm_acl

    assert parse_ids("1-3,7") == [1, 2, 3, 7]
    acl = swarm_acl([1, 2])
    assert acl["default_permission"] == "deny"
    by_id = {r["id"]: r for r in acl["rules"]}
    assert by_id["drone-2"]["key_exprs"] == ["ptzcov/*/drone/2/**"]
    assert "put" not in by_id["serve-config"]["messages"]
    assert {"rules": ["operator"], "subjects": ["operator"]} in acl["policies"]


def test_operator_epoch_moves_forward_across_restarts(tmp_path: object) -> None:
    """A lone operator (peer, no endpoints) restarted with a state file never reuses an epoch."""
    from mesh.operator import OperatorClient

    cfg = MeshConfig(swarm="ep")
    state_file = f"{tmp_path}/op-state.json"
    with OperatorClient(cfg, SK, epoch=5, state_file=state_file) as op:
        assert op.epoch == 5
        v = op.set_view_angle(1, yaw=0.5)
        assert v.version == (5, 1) and op.set_view_angle(1).version == (5, 2)
    with OperatorClient(cfg, SK, state_file=state_file) as op2:
        assert op2.epoch >= 6
    with OperatorClient(cfg, SK, epoch=3, state_file=state_file) as op3:
        assert op3.epoch > op2.epoch  # a smaller requested epoch is raised above the saved one
