"""Where the swarm's mesh is and who the operator is: command line > environment > operator TOML > defaults.

The operator TOML (``--config FILE`` or ``$PTZCOV_OPERATOR_CONFIG``; every key optional, paths relative
to the file; docs/operator.md)::

    mesh = "tls/192.168.10.1:7447"        # or a list of endpoints
    swarm = "alpha"
    operator_key = "operator.key"         # Ed25519 private key (signs configuration and commands)
    operator_public_key = "operator.pub"  # enough for `density show` / `status` without the private key
    state_file = "operator-epoch.json"    # keeps operator versions rising across invocations
    timeout_s = 5.0                       # how long to wait for acks / adoption
    lease_ms = 2000
    scenario = "paper-case-2"             # default region, objective, origin for `density set`
    [tls]                                 # mTLS with the swarm CA (docs/mesh.md)
    ca = "pki/swarm-ca.pem"
    cert = "pki/operator.pem"
    key = "pki/operator.key"
    [origin]                              # the swarm frame's geodetic origin
    lat_deg = 47.397742
    lon_deg = 8.545594
    alt_m = 488.0
    [region]                              # default region Q (swarm frame, m)
    polygon = [[-200, -200], [200, -200], [200, 200], [-200, 200]]
    [objective]                           # default objective (as in a scenario)
    baseline = 1000.0
"""

from __future__ import annotations

import os
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey, Ed25519PublicKey

from companion.coverage.errors import InputError
from companion.coverage.fields import Fields
from companion.operator.errors import EXIT_INPUT, OperatorError
from mesh import MeshConfig, TlsConfig, load_private_key, load_public_key

DEFAULT_MESH = "tcp/127.0.0.1:7447"
DEFAULT_SWARM = "default"
DEFAULT_TIMEOUT_S = 5.0
CONFIG_ENV = "PTZCOV_OPERATOR_CONFIG"

#: geodetic origin of the swarm frame: (lat_deg, lon_deg, alt_m)
Origin = tuple[float, float, float]


@dataclass(frozen=True)
class OperatorSettings:
    """Everything a command needs to reach the swarm, sign, and fill in a density configuration."""

    endpoints: tuple[str, ...] = (DEFAULT_MESH,)
    swarm: str = DEFAULT_SWARM
    mode: str = "client"
    operator_key: Path | None = None
    operator_public_key: str | None = None
    state_file: Path | None = None
    timeout_s: float = DEFAULT_TIMEOUT_S
    lease_ms: int = 2000
    tls: TlsConfig | None = None
    scenario: str | None = None
    origin: Origin | None = None
    region: Any = None  # raw [[x, y], ...] from the config's [region] table
    objective: Mapping[str, Any] | None = None  # raw [objective] table
    source: str = "<command line>"  # the config file, for error messages
    extra: dict[str, Any] = field(default_factory=dict)

    def mesh_config(self) -> MeshConfig:
        """The MeshConfig of the operator's Zenoh session (a client of the swarm's router by default)."""
        try:
            return MeshConfig(swarm=self.swarm, mode=self.mode, connect=self.endpoints, lease_ms=self.lease_ms,
                              tls=self.tls, operator_public_key=self.operator_public_key)
        except ValueError as exc:
            raise OperatorError(f"{self.source}: {exc}", EXIT_INPUT) from None

    def private_key(self) -> Ed25519PrivateKey:
        """The operator's signing key; an OperatorError naming the file if it is missing or wrong."""
        if self.operator_key is None:
            raise OperatorError("an operator key is needed to sign: give --operator-key FILE "
                                "(or operator_key in the operator config)", EXIT_INPUT)
        try:
            return load_private_key(self.operator_key)
        except FileNotFoundError:
            raise OperatorError(f"{self.operator_key}: no such file (the operator key)", EXIT_INPUT) from None
        except (ValueError, TypeError) as exc:
            raise OperatorError(f"{self.operator_key}: not an Ed25519 private key in PEM ({exc})",
                                EXIT_INPUT) from None

    def public_keys(self) -> list[Ed25519PublicKey]:
        """Keys that may have signed the swarm's configuration (from the private key and/or the public one)."""
        out: list[Ed25519PublicKey] = []
        if self.operator_key is not None:
            out.append(self.private_key().public_key())
        if self.operator_public_key is not None:
            try:
                out.append(load_public_key(self.operator_public_key))
            except (OSError, ValueError) as exc:
                raise OperatorError(f"{self.operator_public_key}: not an Ed25519 public key ({exc})",
                                    EXIT_INPUT) from None
        return out

    def epoch_state_file(self) -> Path:
        """Where the operator epoch is kept between invocations (so two commands in one second differ)."""
        if self.state_file is not None:
            return self.state_file
        base = Path(os.environ.get("XDG_STATE_HOME") or Path.home() / ".local" / "state")
        return base / "ptzcov" / f"operator-epoch-{self.swarm}.json"


def load_settings(
    config: str | Path | None = None, *, mesh: tuple[str, ...] = (), swarm: str | None = None,
    operator_key: str | Path | None = None, state_file: str | Path | None = None,
    timeout_s: float | None = None,
) -> OperatorSettings:
    """Merge the operator TOML (if any) with command-line values (which win)."""
    base = read_config(Path(config)) if config else OperatorSettings()
    changes: dict[str, Any] = {}
    if mesh:
        changes["endpoints"] = tuple(mesh)
    if swarm is not None:
        changes["swarm"] = swarm
    if operator_key is not None:
        changes["operator_key"] = Path(operator_key)
    if state_file is not None:
        changes["state_file"] = Path(state_file)
    if timeout_s is not None:
        if not timeout_s > 0:
            raise OperatorError(f"--timeout must be positive, got {timeout_s}", EXIT_INPUT)
        changes["timeout_s"] = float(timeout_s)
    settings = OperatorSettings(**{**base.__dict__, **changes})
    settings.mesh_config()  # refuse a bad swarm name or endpoint list before anything else
    return settings


def read_config(path: Path) -> OperatorSettings:
    """Read an operator TOML; an OperatorError names the file and the key of any problem."""
    source = str(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise OperatorError(f"{source}: no such file (the operator config)", EXIT_INPUT) from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise OperatorError(f"{source}: is not valid TOML: {exc}", EXIT_INPUT) from None
    try:
        return _parse(data, source, path.parent)
    except InputError as exc:
        raise OperatorError(str(exc), EXIT_INPUT) from None


def _path(base: Path, value: str) -> Path:
    p = Path(value).expanduser()
    return p if p.is_absolute() else base / p


def _parse(data: Mapping[str, Any], source: str, base: Path) -> OperatorSettings:
    f = Fields(data, source, "")
    kw: dict[str, Any] = {"source": source}
    if f.has("mesh"):
        raw = f.raw("mesh")
        endpoints = [raw] if isinstance(raw, str) else raw
        if not isinstance(endpoints, list) or not endpoints or not all(isinstance(e, str) for e in endpoints):
            raise f.fail("mesh", f"must be an endpoint string or a non-empty list of them, got {raw!r}")
        kw["endpoints"] = tuple(endpoints)
    kw["swarm"] = f.string("swarm", DEFAULT_SWARM)
    kw["mode"] = f.string("mode", "client", choices=("client", "peer"))
    if f.has("operator_key"):
        kw["operator_key"] = _path(base, f.string("operator_key"))
    if f.has("operator_public_key"):
        pub = f.string("operator_public_key")
        is_hex = len(pub) == 64 and all(c in "0123456789abcdefABCDEF" for c in pub)
        kw["operator_public_key"] = pub if is_hex else str(_path(base, pub))
    if f.has("state_file"):
        kw["state_file"] = _path(base, f.string("state_file"))
    kw["timeout_s"] = float(f.number("timeout_s", DEFAULT_TIMEOUT_S, positive=True))
    kw["lease_ms"] = int(f.integer("lease_ms", 2000, minimum=100))
    if f.has("scenario"):
        name = f.string("scenario")
        candidate = _path(base, name)
        kw["scenario"] = str(candidate) if candidate.exists() else name  # else a shipped name
    tls = f.sub("tls")
    if tls is not None:
        cert = tls.string("cert", None)
        key = tls.string("key", None)
        kw["tls"] = TlsConfig(ca=str(_path(base, tls.string("ca"))),
                              cert=str(_path(base, cert)) if cert else None,
                              key=str(_path(base, key)) if key else None,
                              mtls=_flag(tls, "mtls", True), verify_name=_flag(tls, "verify_name", False))
        tls.done()
    origin = f.sub("origin")
    if origin is not None:
        kw["origin"] = parse_origin(origin)
    region = f.sub("region")
    if region is not None:
        kw["region"] = region.raw("polygon")
        region.done()
    if f.has("objective"):
        obj = f.raw("objective")
        if not isinstance(obj, Mapping):
            raise f.fail("objective", "must be a table")
        kw["objective"] = dict(obj)
    f.done()
    return OperatorSettings(**kw)


def _flag(f: Fields, name: str, default: bool) -> bool:
    value = f.raw(name, default)
    if not isinstance(value, bool):
        raise f.fail(name, f"must be true or false, got {value!r}")
    return value


def parse_origin(f: Fields) -> Origin:
    """An ``[origin]`` table: lat_deg, lon_deg, alt_m (as in a scenario)."""
    origin = (float(f.number("lat_deg", minimum=-90, maximum=90)),
              float(f.number("lon_deg", minimum=-180, maximum=180)),
              float(f.number("alt_m", 0.0)))
    f.done()
    return origin
