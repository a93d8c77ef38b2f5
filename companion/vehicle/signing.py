"""MAVLink 2 signing: the key file and the persisted signing timestamp.

Key file: 32 raw bytes, or 64 hex characters, or a passphrase (the key is then its SHA-256, as MAVProxy's
``signing setup`` does). A key file readable or writable by group or others is refused. The last signing
timestamp is kept next to the key (``<key>.timestamp``) so a restarted companion never reuses a timestamp
(receivers reject frames older than the newest seen on a stream): on start the timestamp is the larger of
now and the stored value + 1.
"""

from __future__ import annotations

import hashlib
import os
import stat
import time
from pathlib import Path

from companion.vehicle.errors import VehicleLinkError

SIGNING_EPOCH_UNIX_S = 1420070400  # 2015-01-01 00:00:00 UTC


def timestamp_now() -> int:
    """Signing timestamp now: units of 10 µs since 2015-01-01."""
    return int((max(time.time(), SIGNING_EPOCH_UNIX_S) - SIGNING_EPOCH_UNIX_S) * 100_000)


def load_signing_key(path: str | os.PathLike[str]) -> bytes:
    """Read a 32-byte key; refuses files that group or others may read or write."""
    p = Path(path)
    try:
        st = p.stat()
    except OSError as exc:
        raise VehicleLinkError(f"signing key {p}: {exc}") from exc
    if st.st_mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise VehicleLinkError(
            f"signing key {p} is accessible by group/others (mode {stat.filemode(st.st_mode)}); chmod 600 it"
        )
    raw = p.read_bytes()
    if len(raw) == 32:
        return raw
    text = raw.decode("utf-8", errors="strict").strip() if raw else ""
    if len(text) == 64:
        try:
            return bytes.fromhex(text)
        except ValueError:
            pass
    if not text:
        raise VehicleLinkError(f"signing key {p} is empty")
    return hashlib.sha256(text.encode("utf-8")).digest()


class TimestampStore:
    """The persisted signing timestamp beside the key file."""

    def __init__(self, key_path: str | os.PathLike[str]) -> None:
        self.path = Path(str(key_path) + ".timestamp")

    def load(self) -> int | None:
        """The stored timestamp, or None."""
        try:
            return int(self.path.read_text().strip())
        except (OSError, ValueError):
            return None

    def initial(self) -> int:
        """The timestamp to start signing with."""
        stored = self.load()
        now = timestamp_now()
        return now if stored is None else max(now, stored + 1)

    def save(self, timestamp: int) -> None:
        """Write atomically, owner-only."""
        tmp = self.path.with_suffix(".tmp")
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        with os.fdopen(fd, "w") as f:
            f.write(f"{int(timestamp)}\n")
        os.replace(tmp, self.path)
