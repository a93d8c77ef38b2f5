"""Receive-side checks that need memory: drop counters, sequence/boot tracking, operator versions."""

from __future__ import annotations

import threading
from collections import OrderedDict


class DropCounters:
    """Thread-safe counts of dropped messages by reason (see ``mesh.messages.REASONS``)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._counts: dict[str, int] = {}

    def count(self, reason: str) -> None:
        with self._lock:
            self._counts[reason] = self._counts.get(reason, 0) + 1

    def snapshot(self) -> dict[str, int]:
        """A copy of the counts, reason -> number dropped."""
        with self._lock:
            return dict(self._counts)

    def total(self) -> int:
        with self._lock:
            return sum(self._counts.values())

    def __getitem__(self, reason: str) -> int:
        with self._lock:
            return self._counts.get(reason, 0)


class SequenceTracker:
    """Per sender: accept a message only if its sequence moves forward within its boot id.

    A new boot id (a restarted process) is accepted if its timestamp is not older than the last
    message accepted from the sender; the boot id left behind is remembered (a bounded number of
    them) so a replay from an earlier boot is refused as ``old_boot``. Bounded in senders too.
    """

    def __init__(self, max_senders: int = 1024, retired_per_sender: int = 8) -> None:
        self._lock = threading.Lock()
        self._cur: OrderedDict[object, tuple[int, int, float]] = OrderedDict()  # sender -> boot, seq, t
        self._retired: dict[object, list[int]] = {}
        self._max = max_senders
        self._retired_max = retired_per_sender

    def check(self, sender: object, boot_id: int, seq: int, t: float) -> str | None:
        """None if accepted (and recorded), else the drop reason ("replay" or "old_boot")."""
        with self._lock:
            cur = self._cur.get(sender)
            if cur is None:
                self._cur[sender] = (boot_id, seq, t)
                if len(self._cur) > self._max:
                    old, _ = self._cur.popitem(last=False)
                    self._retired.pop(old, None)
                return None
            cboot, cseq, ct = cur
            if boot_id == cboot:
                if seq <= cseq:
                    return "replay"
            else:
                retired = self._retired.setdefault(sender, [])
                if boot_id in retired or t < ct:
                    return "old_boot"
                retired.append(cboot)
                del retired[: -self._retired_max]
            self._cur[sender] = (boot_id, seq, t)
            self._cur.move_to_end(sender)
            return None

    def forget(self, sender: object) -> None:
        with self._lock:
            self._cur.pop(sender, None)


def newer(a: tuple[int, int], b: tuple[int, int] | None) -> bool:
    """True if operator version `a` = (epoch, counter) is strictly newer than `b` (None: nothing held)."""
    return b is None or a > b
