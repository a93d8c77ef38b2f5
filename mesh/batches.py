"""State batches: one message per period carrying every drone's newest state, for large local swarms.

Every neighbour state is a Zenoh delivery, and each delivery costs a receiving process about as much as
the work it carries (docs/architecture.md, "Costs the design rests on": ~90 µs, mostly Zenoh's receive path
and wake-ups):
with N drones each one receives (N − 1) × rate of them, so the mesh grows as N². A ``StateBatcher`` (run
inside the router process: ``python -m mesh.router --batch-states-hz 10 --swarm S``) subscribes to
``drone/*/state``, keeps the newest payload of each drone *unopened*, and every period publishes the
ones that arrived since the last batch as one message on ``ptzcov/<swarm>/states``. A drone with
``state_batches = true`` subscribes to that key instead of ``drone/*/state`` and validates each entry
exactly as it would a state received directly (the batcher is trusted with nothing: it neither decodes
nor vouches for what it forwards; an entry whose state names another drone than the entry is dropped as
``key_mismatch``). The price is age: a state waits up to one batch period, which the neighbour table
reports (ages come from each state's own timestamp) and the avoidance barrier allows for.

Wire format (msgpack): ``{"v": SCHEMA_VERSION, "kind": "states", "states": [[drone_id, payload], ...]}``,
capped at ``max_entries × max_state_bytes``.
"""

from __future__ import annotations

import contextlib
import threading
from typing import Any

import msgpack
import zenoh

from mesh import keys
from mesh.messages import DEFAULT_LIMITS, SCHEMA_VERSION, InvalidMessage, Limits, unpack_map

KIND = "states"


def batch_cap(lim: Limits, max_entries: int) -> int:
    """The largest batch a receiver accepts (bytes)."""
    return max_entries * (lim.max_state_bytes + 16) + 64


def encode_batch(entries: list[tuple[int, bytes]]) -> bytes:
    return msgpack.packb({"v": SCHEMA_VERSION, "kind": KIND, "states": [[i, p] for i, p in entries]})


def decode_batch(data: bytes, lim: Limits = DEFAULT_LIMITS, max_entries: int = 64) -> list[tuple[int, bytes]]:
    """The (drone id, state payload) entries of a batch; InvalidMessage if the batch itself is malformed
    (the payloads are not opened here: each is validated as a state by the receiver)."""
    m = unpack_map(data, batch_cap(lim, max_entries))
    if m.get("v") != SCHEMA_VERSION:
        raise InvalidMessage("schema_version", f"batch schema {m.get('v')!r}")
    if m.get("kind") != KIND:
        raise InvalidMessage("unknown_kind", "not a state batch")
    states = m.get("states")
    if not isinstance(states, list) or len(states) > max_entries:
        raise InvalidMessage("malformed", "states is not a list of at most max_entries entries")
    out: list[tuple[int, bytes]] = []
    for e in states:
        if (not isinstance(e, list) or len(e) != 2 or type(e[0]) is not int or not 1 <= e[0] <= keys.MAX_DRONE_ID
                or not isinstance(e[1], bytes) or len(e[1]) > lim.max_state_bytes):
            raise InvalidMessage("malformed", "batch entry is not [drone_id, state bytes]")
        out.append((e[0], e[1]))
    return out


class StateBatcher:
    """Forwards the swarm's states in batches (see the module docstring). Runs on its own thread."""

    def __init__(self, session: zenoh.Session, swarm: str, rate_hz: float, lim: Limits = DEFAULT_LIMITS,
                 max_entries: int = 64) -> None:
        if not 0 < rate_hz <= 100:
            raise ValueError("batch rate must be in (0, 100] Hz")
        self.swarm = keys.check_swarm(swarm)
        self.period_s = 1.0 / rate_hz
        self.lim = lim
        self.max_entries = max_entries
        self.batches = 0
        self.forwarded = 0
        self.refused = 0  # payloads not forwarded: bad key, too large, table full
        self._session = session
        self._sub: Any = None
        self._pub: Any = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> StateBatcher:
        root = keys.swarm_root(self.swarm)
        self._sub = self._session.declare_subscriber(f"{root}/drone/*/state",
                                                     zenoh.handlers.RingChannel(8 * self.max_entries))
        self._pub = self._session.declare_publisher(keys.states_key(self.swarm),
                                                    congestion_control=zenoh.CongestionControl.DROP)
        self._thread = threading.Thread(target=self._run, name="state-batcher", daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        for d in (self._sub, self._pub):
            if d is not None:
                with contextlib.suppress(Exception):
                    d.undeclare()

    def collect(self) -> list[tuple[int, bytes]]:
        """The newest payload per drone among those received since the last call, by drone id."""
        newest: dict[int, bytes] = {}
        for _ in range(8 * self.max_entries):  # bounded: what the ring holds
            sample = self._sub.try_recv()
            if sample is None:
                break
            pk = keys.parse_key(str(sample.key_expr))
            payload = sample.payload.to_bytes()
            if (pk is None or pk.kind != "state" or pk.drone_id is None or pk.swarm != self.swarm
                    or len(payload) > self.lim.max_state_bytes
                    or (pk.drone_id not in newest and len(newest) >= self.max_entries)):
                self.refused += 1
                continue
            newest[pk.drone_id] = payload
        return sorted(newest.items())

    def _run(self) -> None:
        while not self._stop.wait(self.period_s):
            try:
                entries = self.collect()
                if entries:
                    self._pub.put(encode_batch(entries))
                    self.batches += 1
                    self.forwarded += len(entries)
            except Exception:  # the session is closing, or a hostile payload: keep the thread alive
                if self._stop.is_set():
                    return
