"""Operator signatures: Ed25519 end to end over operator configuration and commands.

Wire form of a signed operator message (msgpack map)::

    {"v": 1, "k": "signed", "b": <bin: the inner message's msgpack bytes>, "s": <bin: 64-byte signature>}

The signature covers ``b"ptzcov-op-v1\\x00" + key_expr + b"\\x00" + b`` — binding the message to the
exact key it is published on (a relaying drone cannot move a view-angle config addressed to drone 1
onto drone 2's key, nor a message of one swarm into another). Drones hold only the operator's public
key, so they relay but cannot forge.

Key generation (equivalently with openssl, see docs/mesh.md)::

    python -m mesh.signing keygen --out /etc/ptzcov/operator     # operator.key (private), operator.pub
"""

from __future__ import annotations

import argparse
import os
from collections.abc import Sequence
from pathlib import Path

import msgpack
from cryptography.exceptions import InvalidSignature
from cryptography.hazmat.primitives import serialization
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey, Ed25519PublicKey

from mesh.messages import (
    DEFAULT_LIMITS,
    SCHEMA_VERSION,
    InvalidMessage,
    Limits,
    OperatorMessage,
    from_map,
    size_cap,
    unpack_map,
)

DOMAIN = b"ptzcov-op-v1\x00"
SIG_BYTES = 64


def _signed_bytes(key_expr: str, body: bytes) -> bytes:
    return DOMAIN + key_expr.encode() + b"\x00" + body


def sign(msg: OperatorMessage, key_expr: str, private_key: Ed25519PrivateKey) -> bytes:
    """The signed envelope of `msg` for publication on `key_expr`."""
    body: bytes = msgpack.packb(msg.to_wire(), use_bin_type=True)
    sig = private_key.sign(_signed_bytes(key_expr, body))
    data: bytes = msgpack.packb({"v": SCHEMA_VERSION, "k": "signed", "b": body, "s": sig}, use_bin_type=True)
    if len(data) > size_cap(msg.KIND, msg.limits):
        raise InvalidMessage("too_large", f"{msg.KIND} is {len(data)} bytes")
    return data


def verify(
    data: bytes, key_expr: str, kind: str, public_keys: Sequence[Ed25519PublicKey],
    lim: Limits = DEFAULT_LIMITS,
) -> OperatorMessage:
    """Check the envelope's signature against any trusted key, then decode and validate the body.

    `kind` is what the key carries (density, view_angle, cmd). Raises InvalidMessage with reason
    ``bad_signature`` (no trusted key verifies it) or a validation reason.
    """
    outer = unpack_map(data, size_cap(kind, lim))
    if outer.get("v") != SCHEMA_VERSION:
        raise InvalidMessage("schema_version", repr(outer.get("v"))[:32])
    body, sig = outer.get("b"), outer.get("s")
    if outer.get("k") != "signed" or not isinstance(body, bytes) or not isinstance(sig, bytes):
        raise InvalidMessage("bad_signature", "not a signed envelope")
    if len(sig) != SIG_BYTES or not public_keys:
        raise InvalidMessage("bad_signature", "no signature or no trusted key")
    signed = _signed_bytes(key_expr, body)
    for pk in public_keys:
        try:
            pk.verify(sig, signed)
            break
        except InvalidSignature:
            continue
    else:
        raise InvalidMessage("bad_signature", "no trusted key verifies it")
    msg = from_map(unpack_map(body, size_cap(kind, lim)), lim, expect_kind=kind)
    return msg  # type: ignore[return-value]  # expect_kind guarantees an operator kind


# ------------------------------------------------------------------------------------ keys
def load_private_key(path: str | os.PathLike[str]) -> Ed25519PrivateKey:
    """An Ed25519 private key from a PEM file (PKCS#8, as `openssl genpkey -algorithm ed25519` writes)."""
    key = serialization.load_pem_private_key(Path(path).read_bytes(), password=None)
    if not isinstance(key, Ed25519PrivateKey):
        raise ValueError(f"{path}: not an Ed25519 private key")
    return key


def load_public_key(source: str | os.PathLike[str] | bytes) -> Ed25519PublicKey:
    """An Ed25519 public key from a PEM file path, PEM bytes, or 64 hex characters (raw key)."""
    if isinstance(source, bytes):
        pem = source
    else:
        s = str(source)
        if len(s) == 64 and all(c in "0123456789abcdefABCDEF" for c in s):
            return Ed25519PublicKey.from_public_bytes(bytes.fromhex(s))
        pem = Path(s).read_bytes()
    key = serialization.load_pem_public_key(pem)
    if not isinstance(key, Ed25519PublicKey):
        raise ValueError("not an Ed25519 public key")
    return key


def public_key_hex(key: Ed25519PublicKey) -> str:
    return key.public_bytes(serialization.Encoding.Raw, serialization.PublicFormat.Raw).hex()


def generate_keypair(out_prefix: str | os.PathLike[str]) -> tuple[Path, Path]:
    """Write `<prefix>.key` (PKCS#8 PEM, mode 0600) and `<prefix>.pub` (SubjectPublicKeyInfo PEM)."""
    sk = Ed25519PrivateKey.generate()
    key_path, pub_path = Path(f"{out_prefix}.key"), Path(f"{out_prefix}.pub")
    pem = sk.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                           serialization.NoEncryption())
    fd = os.open(key_path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "wb") as f:
        f.write(pem)
    pub_path.write_bytes(sk.public_key().public_bytes(serialization.Encoding.PEM,
                                                      serialization.PublicFormat.SubjectPublicKeyInfo))
    return key_path, pub_path


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m mesh.signing", description="operator signing keys")
    sub = p.add_subparsers(dest="cmd", required=True)
    g = sub.add_parser("keygen", help="write PREFIX.key and PREFIX.pub (Ed25519)")
    g.add_argument("--out", required=True, help="path prefix, e.g. ./operator")
    s = sub.add_parser("show", help="print the raw public key (hex) of a .pub or .key file")
    s.add_argument("file")
    a = p.parse_args(argv)
    if a.cmd == "keygen":
        k, pub = generate_keypair(a.out)
        print(f"wrote {k} (keep secret) and {pub} (give to every drone)")
        print(public_key_hex(load_public_key(pub)))
    else:
        data = Path(a.file).read_bytes()
        pk = (load_private_key(a.file).public_key() if b"PRIVATE" in data else load_public_key(data))
        print(public_key_hex(pk))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
