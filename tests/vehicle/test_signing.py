"""Signing key files and the persisted timestamp."""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import pytest

from companion.vehicle.errors import VehicleLinkError
from companion.vehicle.signing import TimestampStore, load_signing_key, timestamp_now


def write(path: Path, data: bytes, mode: int) -> Path:
    path.write_bytes(data)
    os.chmod(path, mode)
    return path


def test_key_forms(tmp_path: Path) -> None:
    raw = bytes(range(32))
    assert load_signing_key(write(tmp_path / "raw", raw, 0o600)) == raw
    assert load_signing_key(write(tmp_path / "hex", raw.hex().encode() + b"\n", 0o400)) == raw
    assert (
        load_signing_key(write(tmp_path / "pw", b"swarm secret\n", 0o600)) == hashlib.sha256(b"swarm secret").digest()
    )


def test_key_readable_by_others_refused(tmp_path: Path) -> None:
    with pytest.raises(VehicleLinkError, match="chmod 600"):
        load_signing_key(write(tmp_path / "k", bytes(32), 0o644))
    with pytest.raises(VehicleLinkError):
        load_signing_key(tmp_path / "missing")


def test_timestamp_never_goes_back(tmp_path: Path) -> None:
    store = TimestampStore(tmp_path / "key")
    assert store.load() is None
    future = timestamp_now() + 10_000_000  # 100 s ahead (e.g. the clock was set back)
    store.save(future)
    assert store.initial() == future + 1
    assert (os.stat(store.path).st_mode & 0o077) == 0
