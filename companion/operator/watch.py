"""A live view of the swarm: every drone's latest state and status, and its liveliness token.

Reading needs no key (states and status are unsigned). Messages are validated with the mesh's own
``decode``; an invalid one is counted and ignored. Ages are HLC seconds (docs/mesh.md "Time").
"""

from __future__ import annotations

import contextlib
import threading
from dataclasses import dataclass
from typing import Any

import zenoh

from mesh import DroneState, DroneStatus, InvalidMessage, MeshConfig, decode, keys, open_session
from mesh.timebase import hlc_now


@dataclass(frozen=True)
class DroneSnapshot:
    """What the operator knows of one drone at one moment."""

    drone_id: int
    alive: bool
    state: DroneState | None
    status: DroneStatus | None
    state_age_s: float | None
    status_age_s: float | None


class SwarmWatcher:
    """Subscribes to ``drone/*/state``, ``drone/*/status`` and ``drone/*/alive`` of one swarm."""

    def __init__(self, cfg: MeshConfig, session: zenoh.Session | None = None) -> None:
        self.cfg = cfg
        self._own_session = session is None
        self._session = session
        self._lock = threading.Lock()
        self._states: dict[int, DroneState] = {}
        self._status: dict[int, DroneStatus] = {}
        self._alive: set[int] = set()
        self.invalid = 0
        self._decls: list[Any] = []

    def open(self) -> SwarmWatcher:
        """Open (or reuse) the session and subscribe."""
        if self._session is None:
            self._session = open_session(self.cfg)
        root = keys.swarm_root(self.cfg.swarm)
        try:
            s = self._session
            self._decls.append(s.declare_subscriber(f"{root}/drone/*/state", self._on_sample))
            self._decls.append(s.declare_subscriber(f"{root}/drone/*/status", self._on_sample))
            self._decls.append(s.liveliness().declare_subscriber(f"{root}/drone/*/alive", self._on_alive,
                                                                  history=True))
        except BaseException:
            self.close()
            raise
        return self

    def close(self) -> None:
        """Undeclare, and close the session if this watcher opened it."""
        for d in reversed(self._decls):
            with contextlib.suppress(Exception):
                d.undeclare()
        self._decls.clear()
        if self._own_session and self._session is not None:
            with contextlib.suppress(Exception):
                self._session.close()
            self._session = None

    def __enter__(self) -> SwarmWatcher:
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _on_sample(self, sample: zenoh.Sample) -> None:
        try:
            pk = keys.parse_key(str(sample.key_expr))
            if pk is None or pk.drone_id is None or pk.swarm != self.cfg.swarm:
                return
            m = decode(sample.payload.to_bytes(), self.cfg.limits, expect_kind=pk.kind)
            if getattr(m, "drone_id", None) != pk.drone_id:
                raise InvalidMessage("key_mismatch")
            with self._lock:
                if isinstance(m, DroneState):
                    old = self._states.get(pk.drone_id)
                    if old is None or m.t >= old.t or m.boot_id != old.boot_id:
                        self._states[pk.drone_id] = m
                elif isinstance(m, DroneStatus):
                    olds = self._status.get(pk.drone_id)
                    if olds is None or m.t >= olds.t or m.boot_id != olds.boot_id:
                        self._status[pk.drone_id] = m
        except Exception:  # never let a hostile message kill Zenoh's callback thread
            with self._lock:
                self.invalid += 1

    def _on_alive(self, sample: zenoh.Sample) -> None:
        pk = keys.parse_key(str(sample.key_expr))
        if pk is None or pk.drone_id is None or pk.swarm != self.cfg.swarm:
            return
        with self._lock:
            if sample.kind == zenoh.SampleKind.PUT:
                self._alive.add(pk.drone_id)
            else:
                self._alive.discard(pk.drone_id)

    def now(self) -> float:
        """HLC seconds now."""
        assert self._session is not None, "watcher not open"
        return hlc_now(self._session)

    def alive_ids(self) -> set[int]:
        """Drones whose liveliness token is present."""
        with self._lock:
            return set(self._alive)

    def snapshot(self) -> list[DroneSnapshot]:
        """Every drone seen (by token, state or status), sorted by id."""
        now = self.now()
        scale = self.cfg.time_scale
        with self._lock:
            ids = sorted(self._alive | set(self._states) | set(self._status))
            out = []
            for d in ids:
                st, ss = self._states.get(d), self._status.get(d)
                out.append(DroneSnapshot(
                    d, d in self._alive, st, ss,
                    max(0.0, (now - st.t) * scale) if st else None,
                    max(0.0, (now - ss.t) * scale) if ss else None,
                ))
            return out
