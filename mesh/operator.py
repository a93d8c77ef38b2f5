"""``OperatorClient`` — the operator CLI's side of the mesh: signed configuration, commands, status.

    with OperatorClient(cfg, load_private_key("operator.key")) as op:
        op.publish_density(region=[...], density={"gaussian": [...]}, origin=(lat, lon, alt), baseline=1000.0)
        op.set_view_angle(3, yaw=math.radians(90))
        res = op.command("hold", target="all")          # -> CommandResult(acks={id: Ack}, missing={...})
        views = op.swarm_status(wait_s=1.0)             # -> {id: DroneView}

Versions are (epoch, counter). The epoch defaults to the Unix time in seconds at start-up, raised
above any epoch the swarm already holds (queried at open) and above the one saved in
``state_file`` if given, so a restarted operator — even one with a clock that is behind — always
publishes newer versions. The counter rises with every message.
"""

from __future__ import annotations

import contextlib
import json
import secrets
import threading
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import zenoh
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey

from mesh import keys
from mesh.config import MeshConfig, open_session
from mesh.messages import (
    Ack,
    Command,
    DensityConfig,
    DroneState,
    DroneStatus,
    InvalidMessage,
    OperatorMessage,
    ViewAngleConfig,
    decode,
)
from mesh.signing import sign, verify
from mesh.store import SignedStore
from mesh.timebase import hlc_now
from mesh.validate import DropCounters


@dataclass
class CommandResult:
    """Acks per drone id, and the ids that were expected but did not answer in time."""

    command: Command
    acks: dict[int, Ack] = field(default_factory=dict)
    missing: set[int] = field(default_factory=set)

    @property
    def all_accepted(self) -> bool:
        return not self.missing and all(a.accepted for a in self.acks.values())


@dataclass
class DroneView:
    """What the operator knows of one drone."""

    drone_id: int
    alive: bool = False
    state: DroneState | None = None
    status: DroneStatus | None = None
    state_age_s: float | None = None


class OperatorClient:
    """Signs and publishes operator messages; serves its latest configuration while it runs."""

    def __init__(self, cfg: MeshConfig, private_key: Ed25519PrivateKey, *, epoch: int | None = None,
                 state_file: str | Path | None = None) -> None:
        self.cfg = cfg
        self.swarm = cfg.swarm
        self._sk = private_key
        self._pk = private_key.public_key()
        self._state_file = Path(state_file) if state_file else None
        self._epoch_given = epoch
        self.epoch = 0
        self.counter = 0
        self._lock = threading.Lock()
        self.store = SignedStore()
        self.drops = DropCounters()
        # command id -> (the drones it addressed, None for "all"; their acks by drone id)
        self._acks: dict[int, tuple[frozenset[int] | None, dict[int, Ack]]] = {}
        self._session: zenoh.Session | None = None
        self._decls: list[Any] = []
        # Acks are matched by command id alone, and two operator processes started together (the CLI's land
        # and rtl side by side) must not share one: a random start, not the clock's milliseconds.
        self._next_cid = secrets.randbits(62)

    # ------------------------------------------------------------------ lifecycle
    def open(self, discover_timeout_s: float = 0.5) -> OperatorClient:
        s = self._session = open_session(self.cfg)
        try:
            root = keys.swarm_root(self.swarm)
            self._decls.append(s.declare_subscriber(f"{root}/drone/*/ack", self._on_ack))
            self._decls.append(s.declare_queryable(f"{root}/config/**", self.store.answer))
            held = self._swarm_max_epoch(discover_timeout_s) if self._epoch_given is None else -1
            saved = self._load_state()
            base = self._epoch_given if self._epoch_given is not None else int(time.time())
            self.epoch = max(base, held + 1, saved + 1 if saved >= 0 else 0)
            self.counter = 0
            self._save_state()
        except BaseException:
            self.close()
            raise
        return self

    def close(self) -> None:
        for d in reversed(self._decls):
            with contextlib.suppress(Exception):
                d.undeclare()
        self._decls.clear()
        if self._session is not None:
            with contextlib.suppress(Exception):
                self._session.close()
            self._session = None

    def __enter__(self) -> OperatorClient:
        return self.open() if self._session is None else self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def session(self) -> zenoh.Session:
        assert self._session is not None, "operator not open"
        return self._session

    def now(self) -> float:
        return hlc_now(self.session)

    def _load_state(self) -> int:
        if self._state_file and self._state_file.exists():
            with contextlib.suppress(Exception):
                return int(json.loads(self._state_file.read_text())["epoch"])
        return -1

    def _save_state(self) -> None:
        if self._state_file:
            self._state_file.write_text(json.dumps({"epoch": self.epoch}))

    def _swarm_max_epoch(self, timeout_s: float) -> int:
        best = -1
        for _, msg in self._fetch(f"{keys.swarm_root(self.swarm)}/config/**", timeout_s):
            best = max(best, msg.version[0])
        return best

    def _fetch(self, selector: str, timeout_s: float) -> list[tuple[str, OperatorMessage]]:
        out = []
        for r in self.session.get(selector, target=zenoh.QueryTarget.ALL,
                                  consolidation=zenoh.ConsolidationMode.NONE, timeout=timeout_s):
            if r.ok is None:
                continue
            key = str(r.ok.key_expr)
            pk = keys.parse_key(key)
            if pk is None or pk.kind not in ("density", "view_angle"):
                continue
            try:
                out.append((key, verify(r.ok.payload.to_bytes(), key, pk.kind, [self._pk], self.cfg.limits)))
            except InvalidMessage as e:
                self.drops.count(e.reason)
        return out

    def _version(self) -> tuple[int, int]:
        with self._lock:
            self.counter += 1
            return self.epoch, self.counter

    def _publish(self, key: str, msg: OperatorMessage) -> bytes:
        data = sign(msg, key, self._sk)
        self.store.offer(key, msg.version, data, msg)
        self.session.put(key, data, congestion_control=zenoh.CongestionControl.BLOCK,
                         priority=zenoh.Priority.INTERACTIVE_HIGH)
        return data

    # ------------------------------------------------------------------ configuration
    def publish_density(
        self, *, region: Sequence[tuple[float, float]], density: Mapping[str, Any],
        origin: Sequence[float], baseline: float | None = None, gsd_cm: float | None = None,
        aoi_threshold: float = 0.0, target_coverage: float | None = None,
    ) -> DensityConfig:
        """Sign and publish the region, density and objective (replaces the previous one everywhere)."""
        e, c = self._version()
        msg = DensityConfig(boot_id=e, seq=c, t=self.now(), region=tuple(tuple(p) for p in region),  # type: ignore[misc]
                            density=density, origin=tuple(origin), baseline=baseline,  # type: ignore[arg-type]
                            gsd_cm=gsd_cm, aoi_threshold=aoi_threshold, target_coverage=target_coverage,
                            limits=self.cfg.limits)
        self._publish(keys.density_key(self.swarm), msg)
        return msg

    def set_view_angle(self, drone_id: int, *, yaw: float | None = None, pan: float | None = None,
                       tilt: float | None = None, rate_rad_s: float | None = None,
                       gain: float | None = None) -> ViewAngleConfig:
        """Desired view angles [rad] for one drone (eq. 27); all None clears them."""
        e, c = self._version()
        msg = ViewAngleConfig(boot_id=e, seq=c, t=self.now(), drone_id=drone_id, yaw=yaw, pan=pan, tilt=tilt,
                              rate_rad_s=rate_rad_s, gain=gain, limits=self.cfg.limits)
        self._publish(keys.view_angle_key(self.swarm, drone_id), msg)
        return msg

    def clear_view_angle(self, drone_id: int) -> ViewAngleConfig:
        return self.set_view_angle(drone_id)

    def fetch_density(self, timeout_s: float = 1.0) -> DensityConfig | None:
        """The newest verified density configuration the swarm holds."""
        best: DensityConfig | None = None
        for _, msg in self._fetch(keys.density_key(self.swarm), timeout_s):
            if isinstance(msg, DensityConfig) and (best is None or msg.version > best.version):
                best = msg
        return best

    # ------------------------------------------------------------------ commands
    def _on_ack(self, sample: zenoh.Sample) -> None:
        try:
            pk = keys.parse_key(str(sample.key_expr))
            if pk is None or pk.kind != "ack" or pk.swarm != self.swarm:
                return self.drops.count("bad_key")
            a = decode(sample.payload.to_bytes(), self.cfg.limits, expect_kind="ack")
            if not isinstance(a, Ack) or a.drone_id != pk.drone_id:
                return self.drops.count("key_mismatch")
            with self._lock:
                entry = self._acks.get(a.command_id)
                if entry is None:
                    return None
                addressed, acks = entry
                if addressed is not None and a.drone_id not in addressed:
                    return self.drops.count("not_for_us")
                acks.setdefault(a.drone_id, a)
        except InvalidMessage as e:
            self.drops.count(e.reason)
        except Exception:
            self.drops.count("malformed")
        return None

    def alive_ids(self, timeout_s: float = 0.5) -> set[int]:
        """Drones whose liveliness token is visible now."""
        out = set()
        for r in self.session.liveliness().get(f"{keys.swarm_root(self.swarm)}/drone/*/alive",
                                               timeout=timeout_s):
            if r.ok is not None:
                pk = keys.parse_key(str(r.ok.key_expr))
                if pk is not None and pk.drone_id is not None:
                    out.add(pk.drone_id)
        return out

    def command(self, action: str, target: int | str = keys.ALL, *, expect: Iterable[int] | None = None,
                timeout_s: float = 3.0, retry_s: float = 0.5) -> CommandResult:
        """Sign and send a command; resend the same signed bytes every `retry_s` until every expected
        drone (default: the target, or every live drone for "all") has acked or `timeout_s` passes."""
        if expect is None:
            expect = self.alive_ids() if target == keys.ALL else {int(target)}
        want = set(expect)
        with self._lock:
            self._next_cid = (self._next_cid + 1) & ((1 << 62) - 1)
            cid = self._next_cid
            acks: dict[int, Ack] = {}
            self._acks[cid] = (None if target == keys.ALL else frozenset({int(target)}), acks)
        e, c = self._version()
        cmd = Command(boot_id=e, seq=c, t=self.now(), command_id=cid, action=action, target=target,
                      limits=self.cfg.limits)
        key = keys.cmd_key(self.swarm, target)
        data = sign(cmd, key, self._sk)
        deadline = time.monotonic() + timeout_s
        res = CommandResult(cmd)
        while True:
            self.session.put(key, data, congestion_control=zenoh.CongestionControl.BLOCK,
                             priority=zenoh.Priority.INTERACTIVE_HIGH)
            resend_at = min(deadline, time.monotonic() + retry_s)
            while time.monotonic() < resend_at:
                with self._lock:
                    got = dict(acks)
                if want <= set(got):
                    break
                time.sleep(0.01)
            with self._lock:
                got = dict(acks)
            if want <= set(got) or time.monotonic() >= deadline:
                break
        with self._lock:
            self._acks.pop(cid)
            res.acks = dict(acks)
        res.missing = want - set(res.acks)
        return res

    # ------------------------------------------------------------------ status
    def swarm_status(self, wait_s: float = 1.0) -> dict[int, DroneView]:
        """Listen `wait_s` for states and status; include every drone with a liveliness token."""
        views: dict[int, DroneView] = {}
        lock = threading.Lock()
        root = keys.swarm_root(self.swarm)

        def on(sample: zenoh.Sample) -> None:
            pk = keys.parse_key(str(sample.key_expr))
            if pk is None or pk.drone_id is None or pk.kind not in ("state", "status"):
                return
            try:
                m = decode(sample.payload.to_bytes(), self.cfg.limits, expect_kind=pk.kind)
            except InvalidMessage as e:
                self.drops.count(e.reason)
                return
            if getattr(m, "drone_id", None) != pk.drone_id:
                self.drops.count("key_mismatch")
                return
            with lock:
                v = views.setdefault(pk.drone_id, DroneView(pk.drone_id))
                if isinstance(m, DroneState):
                    v.state = m
                elif isinstance(m, DroneStatus):
                    v.status = m

        subs = [self.session.declare_subscriber(f"{root}/drone/*/state", on),
                self.session.declare_subscriber(f"{root}/drone/*/status", on)]
        try:
            alive = self.alive_ids(timeout_s=min(wait_s, 0.5))
            time.sleep(max(0.0, wait_s))
        finally:
            for s in subs:
                s.undeclare()
        now = self.now()
        with lock:
            for d in alive:
                views.setdefault(d, DroneView(d)).alive = True
            for v in views.values():
                if v.state is not None:
                    v.state_age_s = max(0.0, now - v.state.t)
            return dict(sorted(views.items()))
