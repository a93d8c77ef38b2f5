"""Reading the swarm's signed configuration back: the density map, and who holds which view angle.

Every drone serves the configuration it holds on ``config/**`` (docs/mesh.md); the operator's own
session serves its store too, so replies from our own session id are not counted as holders.
"""

from __future__ import annotations

from collections.abc import Sequence

import zenoh
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PublicKey

from mesh import DensityConfig, InvalidMessage, MeshConfig, ViewAngleConfig, keys, verify
from mesh.messages import from_map, size_cap, unpack_map


def _replies(session: zenoh.Session, selector: str, timeout_s: float) -> list[tuple[str, bytes, str]]:
    """(key, payload, replier zid) of every good reply."""
    out = []
    for r in session.get(selector, target=zenoh.QueryTarget.ALL, consolidation=zenoh.ConsolidationMode.NONE,
                         timeout=timeout_s):
        if r.ok is not None:
            out.append((str(r.ok.key_expr), r.ok.payload.to_bytes(), str(r.replier_id)))
    return out


def read_signed(data: bytes, key: str, kind: str, public_keys: Sequence[Ed25519PublicKey],
                cfg: MeshConfig) -> tuple[object, bool] | None:
    """The operator message in a signed envelope and whether its signature was checked. Without keys the
    body is decoded unverified (for display only); None if it is invalid."""
    try:
        if public_keys:
            return verify(data, key, kind, public_keys, cfg.limits), True
        outer = unpack_map(data, size_cap(kind, cfg.limits))
        body = outer.get("b")
        if not isinstance(body, bytes):
            return None
        return from_map(unpack_map(body, size_cap(kind, cfg.limits)), cfg.limits, expect_kind=kind), False
    except InvalidMessage:
        return None


def fetch_density(session: zenoh.Session, cfg: MeshConfig, public_keys: Sequence[Ed25519PublicKey],
                  timeout_s: float = 1.0) -> tuple[DensityConfig, bool] | None:
    """The newest density configuration any holder serves, and whether its signature was verified."""
    best: tuple[DensityConfig, bool] | None = None
    key = keys.density_key(cfg.swarm)
    for k, data, _ in _replies(session, key, timeout_s):
        if k != key:
            continue
        got = read_signed(data, k, "density", public_keys, cfg)
        if got is not None and isinstance(got[0], DensityConfig) and (
                best is None or got[0].version > best[0].version):
            best = (got[0], got[1])
    return best


def view_angle_holders(session: zenoh.Session, cfg: MeshConfig, drone_id: int, version: tuple[int, int],
                       public_keys: Sequence[Ed25519PublicKey], timeout_s: float = 0.5) -> int:
    """How many other nodes serve drone `drone_id`'s view angles at `version` (or newer)."""
    key = keys.view_angle_key(cfg.swarm, drone_id)
    own = str(session.zid())
    holders = set()
    for k, data, zid in _replies(session, key, timeout_s):
        if zid == own or k != key:
            continue
        got = read_signed(data, k, "view_angle", public_keys, cfg)
        if got is not None and got[1] and isinstance(got[0], ViewAngleConfig) and got[0].version >= version:
            holders.add(zid)
    return len(holders)


def view_angle_ids(session: zenoh.Session, cfg: MeshConfig, public_keys: Sequence[Ed25519PublicKey],
                   timeout_s: float = 1.0) -> set[int]:
    """Drones that currently have view angles set (not cleared) somewhere in the swarm."""
    out: set[int] = set()
    newest: dict[int, ViewAngleConfig] = {}
    for k, data, _ in _replies(session, f"{keys.swarm_root(cfg.swarm)}/config/view_angle/*", timeout_s):
        pk = keys.parse_key(k)
        if pk is None or pk.kind != "view_angle" or pk.drone_id is None:
            continue
        got = read_signed(data, k, "view_angle", public_keys, cfg)
        if got is not None and isinstance(got[0], ViewAngleConfig):
            old = newest.get(pk.drone_id)
            if old is None or got[0].version > old.version:
                newest[pk.drone_id] = got[0]
    for d, m in newest.items():
        if not m.cleared:
            out.add(d)
    return out
