"""Mesh configuration (``MeshConfig``) and Zenoh session set-up (``open_session``).

From a TOML table (the companion's own file, ``[mesh]``)::

    [mesh]
    swarm = "alpha"
    mode = "client"                       # peer | client | router
    listen = []                           # e.g. ["tls/0.0.0.0:7447"]
    connect = ["tcp/127.0.0.1:7447"]
    lease_ms = 2000                       # a cut link is noticed after about this long
    operator_public_key = "/etc/ptzcov/operator.pub"
    state_rate_hz = 10.0
    status_rate_hz = 1.0
    [mesh.tls]                            # all three files from the swarm CA (docs/mesh.md)
    ca = "/etc/ptzcov/ca.pem"
    cert = "/etc/ptzcov/drone-3.pem"
    key = "/etc/ptzcov/drone-3.key"
    mtls = true

On the host multicast scouting is OFF unless ``multicast_scouting = true``; endpoints are explicit.
HLC timestamping is ON (messages' ages need it; see ``mesh.timebase``).
"""

from __future__ import annotations

import json
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import zenoh

from mesh.keys import check_swarm
from mesh.messages import DEFAULT_LIMITS, Limits

# Set as the ZENOH_RUNTIME environment variable of a child process (before it imports zenoh) to run
# Zenoh on one worker thread: 3 threads per process instead of 7, 10-20 % less CPU (docs/architecture.md,
# "Costs the design rests on").
SINGLE_WORKER_RUNTIME = ("(app: (worker_threads: 1, max_blocking_threads: 1), acc: (handover: app), "
                         "tx: (handover: app), rx: (handover: app), net: (handover: app))")

# The router's runtime: the same single worker, but transmission on a thread of its own. A router forwards a
# CongestionControl.BLOCK message by waiting, on the thread that received it, for room in the destination's
# queue; only the tx task frees that room. On one shared worker the tx task then never runs: nothing goes
# out to anyone until the clients' leases expire (with shared memory off, tests/hostile/test_fuzz_mesh.py's
# flood cut the companion off for 2 s; see eclipse-zenoh/zenoh#1876). One more thread, in one process.
ROUTER_RUNTIME = ("(app: (worker_threads: 1, max_blocking_threads: 1), acc: (handover: app), "
                  "tx: (worker_threads: 1), rx: (handover: app), net: (handover: app))")


@dataclass(frozen=True)
class TlsConfig:
    """TLS files (PEM). With ``mtls`` both sides must present a certificate from the CA."""

    ca: str
    cert: str | None = None
    key: str | None = None
    mtls: bool = True
    verify_name: bool = False  # check the peer's certificate names against the endpoint host


@dataclass(frozen=True)
class MeshConfig:
    """Everything the mesh needs to open a session and rate-limit and validate traffic."""

    swarm: str = "default"
    mode: str = "peer"
    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()
    lease_ms: int = 10_000
    multicast_scouting: bool = False
    multicast_interface: str = "auto"
    gossip: bool = True
    timestamping: bool = True
    connect_retry_ms: int = 200
    shared_memory: bool = False  # Zenoh's shared-memory transport between processes on one host
    tls: TlsConfig | None = None
    user: str | None = None
    password: str | None = None
    user_dictionary_file: str | None = None  # routers/listeners: "user:password" lines
    acl_file: str | None = None  # JSON5 file holding the Zenoh `access_control` object
    operator_public_key: str | None = None  # PEM path or 64 hex chars (see mesh.signing)
    state_rate_hz: float = 10.0
    status_rate_hz: float = 1.0
    state_batches: bool = False  # take neighbour states from ptzcov/<swarm>/states (mesh.batches), not one by one
    quiet_after_s: float = 1.0  # a neighbour silent this long leaves the coverage set
    forget_after_s: float = 60.0  # ... and this long, the avoidance set
    max_neighbours: int = 64
    command_max_age_s: float = 30.0  # older signed commands are refused (replay after restart)
    future_tolerance_s: float = 1.0  # timestamps this far ahead of our clock are refused
    time_scale: float = 1.0  # ages are multiplied by this (ptzcov sim --speed K)
    zenoh_overrides: Mapping[str, Any] = field(default_factory=dict)  # raw "key/path" -> value
    limits: Limits = DEFAULT_LIMITS

    def __post_init__(self) -> None:
        check_swarm(self.swarm)
        if self.mode not in ("peer", "client", "router"):
            raise ValueError(f"mode must be peer, client or router, not {self.mode!r}")
        if self.lease_ms < 100:
            raise ValueError("lease_ms must be >= 100")
        if (self.user is None) != (self.password is None):
            raise ValueError("user and password go together")
        for r in (self.state_rate_hz, self.status_rate_hz):
            if not 0 < r <= 100:
                raise ValueError("rates must be in (0, 100] Hz")
        object.__setattr__(self, "listen", tuple(self.listen))
        object.__setattr__(self, "connect", tuple(self.connect))

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> MeshConfig:
        """From a dict such as a parsed ``[mesh]`` TOML table; unknown keys are an error."""
        known = {f.name for f in fields(cls)}
        unknown = set(d) - known
        if unknown:
            raise ValueError(f"unknown mesh config keys: {sorted(unknown)}")
        kw = dict(d)
        if isinstance(kw.get("tls"), Mapping):
            kw["tls"] = TlsConfig(**kw["tls"])
        if isinstance(kw.get("limits"), Mapping):
            lim = kw["limits"]
            lkw: dict[str, Any] = {k: tuple(v) if isinstance(v, list) else v for k, v in lim.items()}
            kw["limits"] = Limits(**lkw)
        for k in ("listen", "connect"):
            if k in kw:
                kw[k] = tuple(kw[k])
        return cls(**kw)

    @classmethod
    def from_toml(cls, path: str | Path, table: str = "mesh") -> MeshConfig:
        with open(path, "rb") as f:
            doc = tomllib.load(f)
        return cls.from_dict(doc.get(table, {}) if table else doc)

    def to_dict(self) -> dict[str, Any]:
        """A plain dict that from_dict reads back (for handing to a child process)."""
        out: dict[str, Any] = {}
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name == "limits":
                if v != DEFAULT_LIMITS:
                    out[f.name] = {g.name: getattr(v, g.name) for g in fields(v)}
                continue
            if isinstance(v, TlsConfig):
                v = {g.name: getattr(v, g.name) for g in fields(v)}
            elif isinstance(v, tuple):
                v = list(v)
            elif isinstance(v, Mapping):
                v = dict(v)
            if v is not None:
                out[f.name] = v
        return out

    def replace(self, **changes: Any) -> MeshConfig:
        d = self.to_dict()
        d.update(changes)
        return MeshConfig.from_dict(d)

    # ------------------------------------------------------------------ zenoh
    def zenoh_settings(self) -> dict[str, Any]:
        """The Zenoh configuration as {"json/path": value} insertions (in order)."""
        retry = {"period_init_ms": self.connect_retry_ms, "period_max_ms": 4 * self.connect_retry_ms,
                 "period_increase_factor": 2}
        s: dict[str, Any] = {
            "mode": self.mode,
            "scouting/multicast/enabled": self.multicast_scouting,
            "scouting/gossip/enabled": self.gossip,
            "timestamping/enabled": {"router": self.timestamping, "peer": self.timestamping,
                                     "client": self.timestamping},
            "transport/link/tx/lease": self.lease_ms,
            "transport/link/tx/keep_alive": 4,
            "listen/endpoints": list(self.listen),
            "connect/endpoints": list(self.connect),
            # A node opened before its peer listens would otherwise wait the 1 s default between tries.
            "connect/retry": retry,
            "listen/retry": retry,
            "transport/shared_memory/enabled": self.shared_memory,
        }
        if self.multicast_scouting:
            s["scouting/multicast/interface"] = self.multicast_interface
        if self.tls is not None:
            t: dict[str, Any] = {"root_ca_certificate": self.tls.ca, "enable_mtls": self.tls.mtls,
                                 "verify_name_on_connect": self.tls.verify_name}
            if self.tls.cert and self.tls.key:
                t.update(listen_certificate=self.tls.cert, listen_private_key=self.tls.key,
                         connect_certificate=self.tls.cert, connect_private_key=self.tls.key)
            s["transport/link/tls"] = t
        if self.user is not None or self.user_dictionary_file is not None:
            u: dict[str, Any] = {}
            if self.user is not None:
                u.update(user=self.user, password=self.password)
            if self.user_dictionary_file is not None:
                u["dictionary_file"] = self.user_dictionary_file
            s["transport/auth/usrpwd"] = u
        if self.acl_file is not None:
            s["access_control"] = _load_json5_object(self.acl_file)
        s.update(self.zenoh_overrides)
        return s

    def to_zenoh_config(self) -> zenoh.Config:
        cfg = zenoh.Config()
        for k, v in self.zenoh_settings().items():
            try:
                cfg.insert_json5(k, json.dumps(v))
            except Exception as e:
                raise ValueError(f"zenoh config {k}={v!r}: {e}") from e
        return cfg


def _load_json5_object(path: str) -> Any:
    """Load the ACL file: JSON5 via zenoh's own parser (a Config holding just that object)."""
    text = Path(path).read_text()
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        pass
    # JSON5 (comments, trailing commas): let zenoh parse it as a config and read the object back.
    tmp = zenoh.Config.from_json5("{access_control: " + text + "}")
    return json.loads(tmp.get_json("access_control"))


def open_session(cfg: MeshConfig) -> zenoh.Session:
    """Open a Zenoh session from `cfg`. Use it as a context manager or close() it (exit hang otherwise).
    With RUST_LOG set (e.g. ``zenoh_transport=debug``) Zenoh's own log goes to stderr (docs/mesh.md)."""
    zenoh.try_init_log_from_env()  # once per process; nothing without RUST_LOG
    return zenoh.open(cfg.to_zenoh_config())
