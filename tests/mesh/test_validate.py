"""Sequence tracking (``mesh.validate.SequenceTracker``): restarts and replays."""

from __future__ import annotations

from mesh.validate import SequenceTracker


def test_sequence_tracker_restart_and_replay() -> None:
    tr = SequenceTracker()
    assert tr.check(1, boot_id=10, seq=1, t=100.0) is None
    assert tr.check(1, 10, 2, 100.1) is None
    assert tr.check(1, 10, 2, 100.1) == "replay"
    assert tr.check(1, 10, 1, 100.2) == "replay"
    assert tr.check(1, 20, 1, 101.0) is None  # restarted: new boot id accepted at seq 1
    assert tr.check(1, 10, 3, 101.1) == "old_boot"  # the previous boot cannot come back
    assert tr.check(1, 30, 1, 50.0) == "old_boot"  # a "new" boot older than what we hold
    assert tr.check(2, 10, 1, 100.0) is None  # senders are independent
