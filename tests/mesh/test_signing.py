"""Operator signatures (``mesh.signing``): only the operator's untampered message on its key verifies; key files."""

from __future__ import annotations

import msgpack
import pytest
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey

from mesh import keys
from mesh.messages import Command, InvalidMessage, ViewAngleConfig
from mesh.signing import generate_keypair, load_private_key, load_public_key, sign, verify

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


def test_keygen_files_load(tmp_path: object) -> None:
    k, p = generate_keypair(f"{tmp_path}/op")
    sk = load_private_key(k)
    pk = load_public_key(p)
    data = sign(cmd(), "ptzcov/s/cmd/all", sk)
    assert verify(data, "ptzcov/s/cmd/all", "cmd", [pk]).seq == 1
    assert oct(k.stat().st_mode & 0o777) == "0o600"
