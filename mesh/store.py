"""Latest signed operator configuration per key, kept and served by every drone (and the operator).

A late joiner queries ``ptzcov/<swarm>/config/**``; every holder answers with the signed bytes
exactly as the operator published them, so the joiner verifies the operator's signature itself —
a relaying drone cannot forge or alter what it serves.
"""

from __future__ import annotations

import threading

import zenoh

from mesh.messages import OperatorMessage
from mesh.validate import newer


class SignedStore:
    """key -> (version, signed bytes, decoded message). Thread-safe; a key only moves forward."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._items: dict[str, tuple[tuple[int, int], bytes, OperatorMessage]] = {}

    def offer(self, key: str, version: tuple[int, int], data: bytes, msg: OperatorMessage) -> str | None:
        """Store if newer. None if stored, "duplicate" if the same version is held, else "stale_version"."""
        with self._lock:
            cur = self._items.get(key)
            if cur is not None and cur[0] == version:
                return "duplicate"
            if not newer(version, cur[0] if cur else None):
                return "stale_version"
            self._items[key] = (version, data, msg)
            return None

    def holds(self, key: str, data: bytes) -> bool:
        """These exact signed bytes are what is held for ``key`` (already verified when stored)."""
        with self._lock:
            it = self._items.get(key)
            return it is not None and it[1] == data

    def get(self, key: str) -> OperatorMessage | None:
        with self._lock:
            it = self._items.get(key)
            return it[2] if it else None

    def version(self, key: str) -> tuple[int, int] | None:
        with self._lock:
            it = self._items.get(key)
            return it[0] if it else None

    def items(self) -> list[tuple[str, bytes]]:
        with self._lock:
            return [(k, v[1]) for k, v in self._items.items()]

    def answer(self, query: zenoh.Query) -> None:
        """Queryable callback: reply with every held item whose key the query's selector matches."""
        try:
            sel = query.key_expr
            for key, data in self.items():
                if zenoh.KeyExpr(key).intersects(sel):
                    query.reply(key, data)
        finally:
            query.drop()
