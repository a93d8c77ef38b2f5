"""Property-based fuzzing of a running companion's mesh inputs (hypothesis): >= 10,000 malformed,
oversized, NaN-laden, replayed, out-of-order, impersonating and forged messages on the keys it subscribes
to. It must not crash, must not let any of them reach its controller (its commands stay those of a lone
drone under the valid map), and must count every one under the reason the message deserves."""

from __future__ import annotations

import math
import time
from collections import Counter
from typing import Any

import msgpack
import pytest
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mesh import keys
from mesh.messages import Command, DensityConfig, encode
from mesh.signing import load_private_key, sign
from tests.harness import wait_until
from tests.hostile.stack import ORIGIN, REGION, SWARM, Stack
from tests.mesh.helpers import state

BATCH = 25
EXAMPLES = 410  # x BATCH = 10,250 messages
FAR = 900  # a valid sender 50 km away: in the neighbour table, never near enough to matter
BOOT_OLD, BOOT_NEW, TOP_SEQ = 11, 12, 1_000_000
Msg = tuple[str, bytes, str]
TARGETS: list[int | str] = [1, "all"]  # key, payload, the drop reason it must be counted under


def _state_wire(drone_id: int, **change: Any) -> dict[str, Any]:
    m: dict[str, Any] = msgpack.unpackb(encode(state(drone_id=drone_id, boot_id=5, seq=1, t=time.time(),
                                                     x=50_000.0)))
    m.update(change)
    return m


def _pack(m: Any) -> bytes:
    return bytes(msgpack.packb(m, use_bin_type=True))


ids = st.integers(2, 65535).filter(lambda i: i != FAR)
ints = st.integers(-(2**63), 2**63 - 1)  # what msgpack can carry
floats_bad = st.sampled_from([math.nan, math.inf, -math.inf])


@st.composite
def garbage_state(draw: st.DrawFn) -> Msg:
    i = draw(ids)
    # 0xc1 is never valid msgpack; other payloads are msgpack but not a map
    data = draw(st.one_of(st.binary(max_size=600).map(lambda b: b"\xc1" + b),
                          st.one_of(ints, st.text(max_size=40), st.lists(ints, max_size=9))
                          .map(_pack)))
    return keys.state_key(SWARM, i), data, "malformed"


@st.composite
def oversized(draw: st.DrawFn) -> Msg:
    kind = draw(st.sampled_from(["state", "density", "cmd"]))
    n = {"state": 4096, "density": 32 * 1024, "cmd": 1024}[kind] + draw(st.integers(1, 2000))
    key = {"state": keys.state_key(SWARM, draw(ids)), "density": keys.density_key(SWARM),
           "cmd": keys.cmd_key(SWARM, draw(st.sampled_from(TARGETS)))}[kind]
    return key, _pack({"v": 1, "k": kind, "pad": b"x" * n}), "too_large"


@st.composite
def nan_state(draw: st.DrawFn) -> Msg:
    i = draw(ids)
    field = draw(st.sampled_from(["pos", "att", "vel", "f", "vmax"]))
    m = _state_wire(i)
    bad = draw(floats_bad)
    if isinstance(m[field], list):
        m[field] = list(m[field])
        m[field][draw(st.integers(0, len(m[field]) - 1))] = bad
    else:
        m[field] = bad
    return keys.state_key(SWARM, i), _pack(m), "non_finite"


@st.composite
def out_of_range_state(draw: st.DrawFn) -> Msg:
    i = draw(ids)
    x = draw(st.floats(1.0e5 + 1.0, 1.0e30) | st.floats(-1.0e30, -1.0e5 - 1.0))
    m = _state_wire(i)
    m["pos"] = [x, 0.0, 40.0]
    return keys.state_key(SWARM, i), _pack(m), "out_of_range"


@st.composite
def impersonating_state(draw: st.DrawFn) -> Msg:
    claimed, real = draw(ids), draw(ids)
    if claimed == real:
        real = claimed % 60000 + 2
    return keys.state_key(SWARM, claimed), _pack(_state_wire(real)), "key_mismatch"


@st.composite
def wrong_header(draw: st.DrawFn) -> Msg:
    i = draw(ids)
    m = _state_wire(i)
    if draw(st.booleans()):
        m["v"] = draw(ints.filter(lambda v: v != 1))
        return keys.state_key(SWARM, i), _pack(m), "schema_version"
    m["k"] = draw(st.sampled_from(["status", "ack", "density", "cmd", "x", ""]))
    return keys.state_key(SWARM, i), _pack(m), "unknown_kind"


@st.composite
def future_state(draw: st.DrawFn) -> Msg:
    i = draw(ids)
    m = _state_wire(i, t=time.time() + draw(st.floats(30.0, 1.0e6)))
    return keys.state_key(SWARM, i), _pack(m), "future_timestamp"


@st.composite
def replayed_state(draw: st.DrawFn) -> Msg:
    # FAR has sent (BOOT_OLD, TOP_SEQ) then restarted with (BOOT_NEW, TOP_SEQ): anything at or below the
    # top sequence of the new boot is a replay or out of order; anything from the old boot an old boot
    if draw(st.booleans()):
        m = _state_wire(FAR, boot=BOOT_NEW, seq=draw(st.integers(0, TOP_SEQ)))
        return keys.state_key(SWARM, FAR), _pack(m), "replay"
    m = _state_wire(FAR, boot=BOOT_OLD, seq=draw(st.integers(0, 2**62)))
    return keys.state_key(SWARM, FAR), _pack(m), "old_boot"


def _forged_density(sk: Ed25519PrivateKey, epoch: int, seq: int, t: float) -> bytes:
    msg = DensityConfig(boot_id=epoch, seq=seq, t=t, region=REGION, origin=ORIGIN, baseline=1000.0,
                        density={"gaussian": [{"weight": 1.0, "center": [-150.0, 0.0], "scale": [20.0, 20.0]}]})
    return sign(msg, keys.density_key(SWARM), sk)


def operator_messages(op_key: Ed25519PrivateKey, held: tuple[int, int]) -> Any:
    rogue = Ed25519PrivateKey.generate()

    @st.composite
    def strat(draw: st.DrawFn) -> Msg:
        choice = draw(st.integers(0, 5))
        now = time.time()
        dk = keys.density_key(SWARM)
        if choice == 0:  # a drone's (or anyone's) own key: not the operator's
            return dk, _forged_density(rogue, held[0] + draw(st.integers(1, 99)), 1, now), "bad_signature"
        if choice == 1:  # the operator's genuine bytes, tampered with
            raw = bytearray(_forged_density(op_key, held[0] + 5, 1, now))
            pos = draw(st.integers(len(raw) - 64, len(raw) - 1))  # inside the signature
            raw[pos] ^= draw(st.integers(1, 255))
            return dk, bytes(raw), "bad_signature"
        if choice == 2:  # genuine but older than the one held: a replay of the operator's past
            epoch = held[0] - draw(st.integers(1, 10**6))
            return dk, _forged_density(op_key, epoch, draw(st.integers(0, 2**40)), now), "stale_version"
        if choice == 3:  # the operator's genuine density envelope moved to another key
            data = _forged_density(op_key, held[0] + 7, 1, now)
            return keys.view_angle_key(SWARM, 1), data, "bad_signature"
        target = draw(st.sampled_from(TARGETS))
        ck = keys.cmd_key(SWARM, target)
        if choice == 4:  # a command signed by a stranger
            c = Command(boot_id=held[0] + 100, seq=1, t=now, command_id=draw(st.integers(0, 2**62)),
                        action=draw(st.sampled_from(["hold", "land", "rtl", "start"])), target=target)
            return ck, sign(c, ck, rogue), "bad_signature"
        # a genuine command from the operator's past (older version than the start it accepted)
        c = Command(boot_id=held[0] - draw(st.integers(1, 1000)), seq=1, t=now, command_id=7, action="land",
                    target=target)
        return ck, sign(c, ck, op_key), "stale_version"

    return strat()


def _drops(stack: Stack) -> dict[str, int]:
    recs = stack.records("stats")
    return dict(recs[-1]["drops"]) if recs else {}
@pytest.mark.timeout(300)
def test_fuzzed_mesh_messages_never_reach_the_controller(covering: tuple[Stack, Any]) -> None:
    import zenoh

    from mesh.config import MeshConfig, open_session

    stack, good = covering
    op_key = load_private_key(stack.operator_key)
    held = good.version
    # the operator's start command: later commands in the record must be none
    events_before = [e for e in stack.records("event") if e["event"] in ("command", "view_angle", "map")]
    maps_before = len(stack.records("map"))
    sent: Counter[str] = Counter()
    strategy = st.one_of(garbage_state(), oversized(), nan_state(), out_of_range_state(), impersonating_state(),
                         wrong_header(), future_state(), replayed_state(), operator_messages(op_key, held))
    cfg = MeshConfig(swarm=SWARM, mode="client", connect=(stack.endpoint,))
    with open_session(cfg) as s:
        pubs: dict[str, Any] = {}

        def put(key: str, data: bytes) -> None:
            if key not in pubs:
                pubs[key] = s.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK,
                                                reliability=zenoh.Reliability.RELIABLE)
            pubs[key].put(data)

        # the valid far sender, then its restart: the ground truth for the replay / old-boot cases
        t0 = time.time()
        put(keys.state_key(SWARM, FAR), _pack(_state_wire(FAR, boot=BOOT_OLD, seq=TOP_SEQ, t=t0)))
        time.sleep(0.3)
        put(keys.state_key(SWARM, FAR), _pack(_state_wire(FAR, boot=BOOT_NEW, seq=TOP_SEQ, t=t0 + 0.1)))
        time.sleep(0.5)
        base = _drops(stack)

        @settings(max_examples=EXAMPLES, deadline=None, database=None, derandomize=True,
                  suppress_health_check=list(HealthCheck))
        @given(st.lists(strategy, min_size=BATCH, max_size=BATCH))
        def fuzz(batch: list[Msg]) -> None:
            for key, data, reason in batch:
                put(key, data)
                sent[reason] += 1
            time.sleep(0.002)  # ~10 k messages/s at most: a radio would be slower still

        fuzz()
        for p in pubs.values():
            p.undeclare()
    total = sum(sent.values())
    assert total >= 10_000, sent
    expected = {r: base.get(r, 0) + n for r, n in sent.items()}

    def counted() -> bool:
        now = _drops(stack)
        return all(now.get(r, 0) >= n for r, n in expected.items())

    wait_until(counted, 60, 0.5)
    now = _drops(stack)
    assert stack.companion.alive(), stack.companion.tail()
    for reason, n in expected.items():
        assert now.get(reason, 0) == n, (reason, now.get(reason, 0), n, now, dict(sent))
    unexpected = {r: c - base.get(r, 0) for r, c in now.items() if r not in expected and c != base.get(r, 0)}
    assert not unexpected, unexpected
    # nothing reached the application: no command, view angle or map beyond what the operator did
    after = [e for e in stack.records("event") if e["event"] in ("command", "view_angle", "map")]
    assert after == events_before
    # and the flood never cut the companion off the mesh (it would have paused: "mesh: silent")
    assert not [e for e in stack.records("event") if e["event"] in ("mesh", "paused")]
    assert len(stack.records("map")) == maps_before
    # nothing reached the controller: a lone drone throughout (FAR is 50 km away, everyone else invalid)
    ticks = stack.records("tick")
    assert len(ticks) > 20
    assert all(t["neighbours"] == [] for t in ticks), [t["neighbours"] for t in ticks if t["neighbours"]][:3]
    status = stack.status()
    assert status is not None and status.mode == "coverage" and status.config_version == held, status
    assert status.drops >= total
