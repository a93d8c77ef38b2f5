"""``DroneMeshNode`` — what a companion process uses to take part in the mesh.

    node = DroneMeshNode(cfg, drone_id=3, origin=(47.397, 8.545, 488.0)).start()
    node.publish_state(x=.., y=.., z=.., yaw=.., pan=.., tilt=.., focal_mm=.., vx=.., vy=.., vz=..,
                       speed_limit_m_s=5.0, footprint=[(x, y), ...], camera=CameraSpec(...))
    now = node.now()                                   # HLC seconds
    node.neighbours.coverage_neighbours(own_footprint, now)
    node.neighbours.avoidance_neighbours((x, y, z), detection_radius_m=35.0, now=now)
    for ev in node.events.drain(): ...                 # ConfigChanged, ViewAngleChanged, CommandReceived, ...
    node.ack(cmd, accepted=True)
    node.close()

Subscribes neighbours' states and liveliness tokens, the operator's configuration (density and
every drone's view angle, all kept and served to late joiners) and commands addressed to this drone
or to all. Every message is validated; failures are dropped and counted in ``node.drops`` by
reason. Zenoh callbacks never block: they validate, update the table and hand events to the sink.
``publish_state``/``publish_status`` are rate-limited to the configured rates (they return None
when a call comes too soon).
"""

from __future__ import annotations

import contextlib
import math
import random
import secrets
import threading
import time
from collections.abc import Sequence
from typing import Any, Literal

import zenoh
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PublicKey

from mesh import keys
from mesh.batches import decode_batch
from mesh.config import MeshConfig, open_session
from mesh.events import (
    CommandReceived,
    ConfigChanged,
    Event,
    EventSink,
    NeighbourAlive,
    QueueSink,
    StateReceived,
    ViewAngleChanged,
)
from mesh.messages import (
    Ack,
    CameraSpec,
    Command,
    DensityConfig,
    DroneState,
    DroneStatus,
    InvalidMessage,
    ViewAngleConfig,
    decode,
    encode,
)
from mesh.neighbours import NeighbourTable
from mesh.signing import load_public_key, verify
from mesh.store import SignedStore
from mesh.timebase import hlc_now
from mesh.validate import DropCounters, SequenceTracker

ORIGIN_TOL_DEG = 1e-7  # ~1 cm
ORIGIN_TOL_M = 0.01
#: batches held between two ``drain_states`` (1.6 s at 10 Hz; the oldest go first): a tick later than
#: that still meets every drone that published in the last 1.6 s
BATCHES_HELD = 16
#: a far neighbour's footprint box stays at least this far from ours (m) before its states are deferred:
#: room for a gimbal swing (an overlap missed for under ``quiet_after_s`` costs coverage, not safety)
FAR_FOOTPRINT_MARGIN_M = 20.0
#: ... and its held state is younger than ``quiet_after_s`` by at least this (s): still fresh for the queries
#: that follow the drain (a slow tick's drains come up to ``quiet_after_s`` apart, and each may defer it)
FAR_FRESHNESS_MARGIN_S = 0.1


def new_boot_id() -> int:
    """A random 63-bit boot id: a restarted process is a new sender."""
    return secrets.randbits(63)


def same_origin(a: Sequence[float], b: Sequence[float]) -> bool:
    return (abs(a[0] - b[0]) <= ORIGIN_TOL_DEG and abs(a[1] - b[1]) <= ORIGIN_TOL_DEG
            and abs(a[2] - b[2]) <= ORIGIN_TOL_M)


class DroneMeshNode:
    """One drone's mesh endpoint. Not restartable: create a new one (with a new boot id)."""

    def __init__(
        self, cfg: MeshConfig, drone_id: int, *, origin: Sequence[float],
        sink: EventSink | None = None, operator_keys: Sequence[Ed25519PublicKey] | None = None,
        state_events: bool = False, config_refresh_s: float = 30.0, poll_states: bool = False,
        far_clearance_m: float | None = None, drain_slowdown: int = 1,
    ) -> None:
        self.cfg = cfg
        #: with ``poll_states``: drains may come up to this many times further apart than at the control
        #: loop's nominal rate (the tick-rate governor's largest divisor), so the ring of states one by one
        #: holds that many times more (a ring that overflows loses states uncounted)
        self.drain_slowdown = max(1, int(drain_slowdown))
        self.drone_id = keys.check_drone_id(drone_id)
        self.swarm = cfg.swarm
        self.origin = (float(origin[0]), float(origin[1]), float(origin[2]))
        self.events: Any = sink if sink is not None else QueueSink()
        if operator_keys is None:
            operator_keys = [load_public_key(cfg.operator_public_key)] if cfg.operator_public_key else []
        self.operator_keys = list(operator_keys)
        self.state_events = state_events
        self.poll_states = poll_states
        self.config_refresh_s = config_refresh_s
        self.boot_id = new_boot_id()
        self._rng = random.Random(self.boot_id)
        self.drops = DropCounters()
        #: batch entries never opened because a newer batch in the same drain had that drone's state
        self.superseded_states = 0
        #: with batches: neighbours this far (m, horizontal; the avoidance detection radius) and farther
        #: are opened only as often as they must be to stay fresh (``_far_ids``); None: every drain
        self.far_clearance_m = far_clearance_m
        #: batch entries not opened because their drone is far and its held state recent (``far_ids``)
        self.far_states_deferred = 0
        self._last_drain_mono = -math.inf
        self.neighbours = NeighbourTable(
            drone_id, quiet_after_s=cfg.quiet_after_s, forget_after_s=cfg.forget_after_s,
            max_entries=cfg.max_neighbours, time_scale=cfg.time_scale,
        )
        self.store = SignedStore()
        self._seqs = SequenceTracker(max_senders=4 * cfg.max_neighbours)
        self._seq = 0
        self._seq_lock = threading.Lock()
        self._min_state_dt = 0.95 / cfg.state_rate_hz
        self._min_status_dt = 0.95 / cfg.status_rate_hz
        self._last_state_mono = -math.inf
        self._last_status_mono = -math.inf
        self._next_prune_mono = -math.inf
        self._cmd_lock = threading.Lock()
        self._last_cmd: tuple[int, int] | None = None
        self._last_ack: tuple[tuple[int, int], bytes] | None = None
        self._stop = threading.Event()
        self._decls: list[Any] = []
        self._session: zenoh.Session | None = None
        self._fetcher: threading.Thread | None = None
        self.last_state: DroneState | None = None
        self._state_sub: Any = None

    # ------------------------------------------------------------------ lifecycle
    def start(self, fetch_timeout_s: float = 1.0) -> DroneMeshNode:
        """Open the session, declare everything, and fetch the current configuration in the background."""
        s = self._session = open_session(self.cfg)
        try:
            root = keys.swarm_root(self.swarm)
            self._pub_state = s.declare_publisher(keys.state_key(self.swarm, self.drone_id),
                                                  congestion_control=zenoh.CongestionControl.DROP)
            self._pub_status = s.declare_publisher(keys.status_key(self.swarm, self.drone_id))
            self._pub_ack = s.declare_publisher(keys.ack_key(self.swarm, self.drone_id),
                                                congestion_control=zenoh.CongestionControl.BLOCK,
                                                priority=zenoh.Priority.INTERACTIVE_HIGH)
            self._decls += [self._pub_state, self._pub_status, self._pub_ack]
            state_keys = keys.states_key(self.swarm) if self.cfg.state_batches else f"{root}/drone/*/state"
            if self.poll_states:  # kept in Zenoh until drain_states(): no Python thread wakes per state
                self._state_sub = s.declare_subscriber(state_keys, zenoh.handlers.RingChannel(self.state_buffer))
                self._decls.append(self._state_sub)
            else:
                self._decls.append(s.declare_subscriber(state_keys, self._on_state))
            self._decls.append(s.liveliness().declare_subscriber(f"{root}/drone/*/alive", self._on_alive,
                                                                  history=True))
            self._decls.append(s.declare_subscriber(f"{root}/config/**", self._on_config))
            self._decls.append(s.declare_subscriber(f"{root}/cmd/all", self._on_cmd))
            self._decls.append(s.declare_subscriber(keys.cmd_key(self.swarm, self.drone_id), self._on_cmd))
            self._decls.append(s.declare_queryable(f"{root}/config/**", self.store.answer))
            self._decls.append(s.liveliness().declare_token(keys.alive_key(self.swarm, self.drone_id)))
        except BaseException:
            self.close()
            raise
        self._fetcher = threading.Thread(target=self._fetch_loop, args=(fetch_timeout_s,),
                                         name=f"mesh-fetch-{self.drone_id}", daemon=True)
        self._fetcher.start()
        return self

    def close(self) -> None:
        """Undeclare everything (the liveliness token goes first) and close the session."""
        self._stop.set()
        for d in reversed(self._decls):
            with contextlib.suppress(Exception):
                d.undeclare()
        self._decls.clear()
        if self._session is not None:
            with contextlib.suppress(Exception):
                self._session.close()
        if self._fetcher is not None and self._fetcher is not threading.current_thread():
            self._fetcher.join(timeout=3.0)

    def __enter__(self) -> DroneMeshNode:
        return self.start() if self._session is None else self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def session(self) -> zenoh.Session:
        assert self._session is not None, "node not started"
        return self._session

    def now(self) -> float:
        """HLC time now (s since the Unix epoch) — the time base of every message's ``t``."""
        return hlc_now(self.session)

    @property
    def state_buffer(self) -> int:
        """Samples held between two ``drain_states`` calls with ``poll_states`` (the oldest go first): states
        one by one (``8 × max_neighbours × drain_slowdown``), or batches (each already the newest state of
        every drone that sent one; 16 hold 1.6 s, more than the slowest governed tick's 0.5 s)."""
        return BATCHES_HELD if self.cfg.state_batches else 8 * self.cfg.max_neighbours * self.drain_slowdown

    def drain_states(self) -> int:
        """With ``poll_states``: validate and record every neighbour state received since the last call
        (the caller's thread does the work, once per control tick, as ``VehicleLink.drain`` does for
        MAVLink). Returns how many samples were taken; 0 without ``poll_states``.

        States one by one are all validated, oldest first. Batches are read newest first, and a drone's
        entry in an older batch is not opened once a newer one of it has been accepted (counted in
        ``superseded_states``): the table keeps only the newest anyway, and a tick that comes late
        (a loaded machine) would otherwise validate every drone's state once per batch it missed."""
        sub = self._state_sub
        if sub is None:
            return 0
        samples = []
        for _ in range(self.state_buffer):  # bounded: at most what the ring can hold
            try:
                sample = sub.try_recv()
            except Exception:  # the session is closing
                break
            if sample is None:
                break
            samples.append(sample)
        now = self.now()
        if not self.cfg.state_batches:
            for sample in samples:
                self._on_state(sample, now)
            return len(samples)
        mono = time.monotonic()
        interval_s = (mono - self._last_drain_mono) * self.cfg.time_scale
        self._last_drain_mono = mono
        taken: set[int] = set()
        far = self._far_ids(now, interval_s) if samples else set()
        for sample in reversed(samples):
            self._on_state(sample, now, taken, far)
        return len(samples)

    def _far_ids(self, now: float, interval_s: float) -> set[int]:
        """Far neighbours whose held state is fresh now (by ``FAR_FRESHNESS_MARGIN_S`` at least) and whose
        drone stays out of reach for ``quiet_after_s`` plus the interval since the last drain
        (``interval_s``, scaled seconds): the queries right after this drain see it fresh, and the first
        drain that finds it older is not allowed to defer it again. The travel bound covers both drones'
        moves since their held states (each younger than ``quiet_after_s``) and until the next drain, if
        that comes as long after this one as this one after the last."""
        own, quiet = self.last_state, self.cfg.quiet_after_s
        if self.far_clearance_m is None or own is None or interval_s >= quiet:
            return set()
        if (now - own.t) * self.cfg.time_scale > quiet - FAR_FRESHNESS_MARGIN_S:
            return set()  # without a recent own state we do not know what is far
        return self.neighbours.far_ids(own, now, self.far_clearance_m, FAR_FOOTPRINT_MARGIN_M,
                                       younger_than_s=quiet - FAR_FRESHNESS_MARGIN_S,
                                       travel_s=quiet + interval_s)

    def _next_seq(self) -> int:
        with self._seq_lock:
            self._seq += 1
            return self._seq

    # ------------------------------------------------------------------ publishing
    def publish_state(
        self, *, x: float, y: float, z: float, yaw: float, pan: float, tilt: float, focal_mm: float,
        vx: float, vy: float, vz: float, speed_limit_m_s: float,
        footprint: Sequence[tuple[float, float]], camera: CameraSpec, force: bool = False,
    ) -> DroneState | None:
        """Publish own state if the state rate allows (or `force`); returns what was sent or None.

        Raises InvalidMessage if the state would not pass a receiver's validation.
        """
        mono = time.monotonic()
        if not force and mono - self._last_state_mono < self._min_state_dt:
            return None
        st = DroneState(
            drone_id=self.drone_id, boot_id=self.boot_id, seq=self._next_seq(), t=self.now(),
            x=x, y=y, z=z, yaw=yaw, pan=pan, tilt=tilt, focal_mm=focal_mm, vx=vx, vy=vy, vz=vz,
            speed_limit_m_s=speed_limit_m_s, footprint=tuple(tuple(p) for p in footprint),  # type: ignore[misc]
            camera=camera, limits=self.cfg.limits,
        )
        self._pub_state.put(encode(st))
        self._last_state_mono = mono
        self.last_state = st
        if mono >= self._next_prune_mono:  # forget long-silent neighbours about once a second
            self._next_prune_mono = mono + 1.0
            self.neighbours.prune(st.t)
        return st

    def publish_status(
        self, mode: str, *, cost_share: float = 0.0, gradient_norm: float = 0.0,
        link: dict[str, float] | None = None, force: bool = False,
        config_version: tuple[int, int] | Literal["held"] | None = "held",
    ) -> DroneStatus | None:
        """Publish diagnostics if the status rate allows (or `force`). `config_version`: the density
        version the application runs ("held": the one this node holds; they differ when the application
        refused a map the node verified, e.g. a negative scale, and kept its previous one)."""
        mono = time.monotonic()
        if not force and mono - self._last_status_mono < self._min_status_dt:
            return None
        d = self.density
        version = (d.version if d else None) if config_version == "held" else config_version
        st = DroneStatus(
            drone_id=self.drone_id, boot_id=self.boot_id, seq=self._next_seq(), t=self.now(), mode=mode,
            cost_share=cost_share, gradient_norm=gradient_norm, link=link or {},
            config_version=version, drops=self.drops.total(), limits=self.cfg.limits,
        )
        self._pub_status.put(encode(st))
        self._last_status_mono = mono
        return st

    def ack(self, command: Command, accepted: bool, detail: str = "") -> Ack:
        """Answer an operator command (repeated automatically if the operator resends it)."""
        a = Ack(drone_id=self.drone_id, boot_id=self.boot_id, seq=self._next_seq(), t=self.now(),
                command_id=command.command_id, accepted=accepted, detail=detail)
        data = encode(a)
        with self._cmd_lock:
            self._last_ack = (command.version, data)
        self._pub_ack.put(data)
        return a

    # ------------------------------------------------------------------ current configuration
    @property
    def density(self) -> DensityConfig | None:
        """The current operator density configuration (None until one arrives)."""
        m = self.store.get(keys.density_key(self.swarm))
        return m if isinstance(m, DensityConfig) else None

    @property
    def view_angle(self) -> ViewAngleConfig | None:
        """The current view-angle configuration for this drone (None: never set)."""
        m = self.store.get(keys.view_angle_key(self.swarm, self.drone_id))
        return m if isinstance(m, ViewAngleConfig) else None

    # ------------------------------------------------------------------ callbacks (never block)
    def _emit(self, ev: Event) -> None:
        if not self.events.put(ev):
            self.drops.count("app_queue_full")

    def _drop(self, reason: str) -> None:
        self.drops.count(reason)

    def _on_state(self, sample: zenoh.Sample, now: float | None = None, taken: set[int] | None = None,
                  far: frozenset[int] | set[int] = frozenset()) -> None:
        try:
            pk = keys.parse_key(str(sample.key_expr))
            if pk is None or pk.kind not in ("state", "states"):
                return self._drop("bad_key")
            if pk.swarm != self.swarm:
                return self._drop("wrong_swarm")
            if pk.kind == "states":
                return self._on_batch(sample.payload.to_bytes(), now, taken, far)
            assert pk.drone_id is not None
            self._accept_state(pk.drone_id, sample.payload.to_bytes(), now)
        except Exception:  # never let a hostile message kill the callback thread
            self._drop("malformed")
        return None

    def _on_batch(self, data: bytes, now: float | None, taken: set[int] | None = None,
                  far: frozenset[int] | set[int] = frozenset()) -> None:
        """The entries of one batch; with ``taken`` (drones already accepted from a newer batch, updated
        here) only the others are opened, and not those in ``far`` either."""
        try:
            entries = decode_batch(data, self.cfg.limits, self.cfg.max_neighbours)
        except InvalidMessage as e:
            return self._drop(e.reason)
        now = self.now() if now is None else now
        for drone_id, payload in entries:
            if taken is None:
                self._accept_state(drone_id, payload, now)
            elif drone_id in taken:
                self.superseded_states += 1
            elif drone_id in far:
                self.far_states_deferred += 1
            elif self._accept_state(drone_id, payload, now):
                taken.add(drone_id)
        return None

    def _accept_state(self, key_id: int, payload: bytes, now: float | None) -> bool:
        """Validate one state that came on the key of drone ``key_id`` and record it; False if dropped."""
        try:
            if key_id == self.drone_id:
                return False  # our own, delivered locally
            try:
                st = decode(payload, self.cfg.limits, expect_kind="state")
            except InvalidMessage as e:
                return self._refuse(e.reason)
            assert isinstance(st, DroneState)
            if st.drone_id != key_id:
                return self._refuse("key_mismatch")
            if now is None:
                now = self.now()
            if st.t > now + self.cfg.future_tolerance_s:
                return self._refuse("future_timestamp")
            why = self._seqs.check(("state", st.drone_id), st.boot_id, st.seq, st.t)
            if why:
                return self._refuse(why)
            if not self.neighbours.update(st, now):
                return self._refuse("table_full")
            if self.state_events:
                self._emit(StateReceived(st))
            return True
        except Exception:  # never let a hostile message kill the callback thread
            return self._refuse("malformed")

    def _refuse(self, reason: str) -> bool:
        self.drops.count(reason)
        return False

    def _on_alive(self, sample: zenoh.Sample) -> None:
        pk = keys.parse_key(str(sample.key_expr))
        if pk is None or pk.kind != "alive" or pk.swarm != self.swarm or pk.drone_id is None:
            return self._drop("bad_key")
        if pk.drone_id == self.drone_id:
            return None
        alive = sample.kind == zenoh.SampleKind.PUT
        self.neighbours.set_alive(pk.drone_id, alive)
        self._emit(NeighbourAlive(pk.drone_id, alive))
        return None

    def _on_config(self, sample: zenoh.Sample) -> None:
        try:
            self.offer_config(str(sample.key_expr), sample.payload.to_bytes())
        except Exception:
            self._drop("malformed")

    def offer_config(self, key: str, data: bytes) -> str | None:
        """Verify and, if newer, adopt a signed configuration. None if adopted, else the reason."""
        pk = keys.parse_key(key)
        if pk is None or pk.kind not in ("density", "view_angle"):
            self._drop("bad_key")
            return "bad_key"
        if pk.swarm != self.swarm:
            self._drop("wrong_swarm")
            return "wrong_swarm"
        if self.store.holds(key, data):
            # what we hold, again (every holder answers a refresh query): verified when it was stored
            return "duplicate"
        try:
            msg = verify(data, key, pk.kind, self.operator_keys, self.cfg.limits)
        except InvalidMessage as e:
            self._drop(e.reason)
            return e.reason
        why: str | None = None
        if msg.t > self.now() + self.cfg.future_tolerance_s:
            why = "future_timestamp"
        elif isinstance(msg, DensityConfig) and not same_origin(msg.origin, self.origin):
            why = "origin_mismatch"
        elif isinstance(msg, ViewAngleConfig) and msg.drone_id != pk.drone_id:
            why = "key_mismatch"
        if why is None:
            why = self.store.offer(key, msg.version, data, msg)
            if why is None:
                if isinstance(msg, DensityConfig):
                    self._emit(ConfigChanged(msg))
                elif isinstance(msg, ViewAngleConfig) and msg.drone_id == self.drone_id:
                    self._emit(ViewAngleChanged(msg))
                return None
            if why == "duplicate":
                return why  # the version we hold, signed again (other bytes): not an attack
        self._drop(why)
        return why

    def _on_cmd(self, sample: zenoh.Sample) -> None:
        try:
            self._handle_cmd(str(sample.key_expr), sample.payload.to_bytes())
        except Exception:
            self._drop("malformed")

    def _handle_cmd(self, key: str, data: bytes) -> None:
        pk = keys.parse_key(key)
        if pk is None or pk.kind != "cmd" or pk.swarm != self.swarm:
            return self._drop("bad_key")
        try:
            cmd = verify(data, key, "cmd", self.operator_keys, self.cfg.limits)
        except InvalidMessage as e:
            return self._drop(e.reason)
        assert isinstance(cmd, Command)
        if cmd.target != (pk.drone_id if pk.drone_id is not None else keys.ALL):
            return self._drop("key_mismatch")
        if cmd.target not in (keys.ALL, self.drone_id):
            return self._drop("not_for_us")
        now = self.now()
        if cmd.t > now + self.cfg.future_tolerance_s:
            return self._drop("future_timestamp")
        if (now - cmd.t) * self.cfg.time_scale > self.cfg.command_max_age_s:
            return self._drop("stale_command")
        with self._cmd_lock:
            if self._last_cmd is not None and cmd.version <= self._last_cmd:
                resend = self._last_ack[1] if self._last_ack and self._last_ack[0] == cmd.version else None
                if resend is None:
                    return self._drop("stale_version")
            else:
                self._last_cmd = cmd.version
                resend = None
        if resend is not None:
            self._pub_ack.put(resend)  # the operator retried: our ack was lost
            return None
        self._emit(CommandReceived(cmd))
        return None

    # ------------------------------------------------------------------ late join / anti-entropy
    def fetch_config(self, timeout_s: float = 1.0) -> int:
        """Ask every holder for the current configuration; returns how many replies were adopted."""
        root = keys.swarm_root(self.swarm)
        adopted = 0
        replies = self.session.get(f"{root}/config/**", target=zenoh.QueryTarget.ALL,
                                   consolidation=zenoh.ConsolidationMode.NONE, timeout=timeout_s)
        for r in replies:
            if r.ok is None:
                continue
            if self.offer_config(str(r.ok.key_expr), r.ok.payload.to_bytes()) is None:
                adopted += 1
        return adopted

    def refresh_delay_s(self) -> float:
        """Wall seconds to the next configuration refresh: ``config_refresh_s`` × a factor in [0.5, 1.5)
        drawn afresh each time. Every holder answers a refresh, so drones that started together and
        refreshed in step would flood the mesh with N² replies at once, every period."""
        return self.config_refresh_s * (0.5 + self._rng.random())

    def _fetch_loop(self, timeout_s: float) -> None:
        delay = 0.0
        while not self._stop.wait(delay):
            with contextlib.suppress(Exception):
                self.fetch_config(timeout_s)
            if self.config_refresh_s <= 0:
                return
            delay = self.refresh_delay_s()
