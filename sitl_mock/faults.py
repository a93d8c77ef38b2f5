"""Fault state of one vehicle (set from the CLI and the control interface)."""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class Faults:
    """Link and vehicle faults. Times are sim seconds; link faults apply to both links, both ways."""

    loss_pct: float = 0.0  # each datagram dropped with this probability, each direction
    latency_ms: float = 0.0  # added one-way delay (wall milliseconds)
    jitter_ms: float = 0.0  # + uniform 0..jitter_ms on top (so packets may reorder)
    blackout_until: float = -1.0  # sim time until which every datagram is dropped
    gps_loss: bool = False
    gimbal_stuck: bool = False
    drop_ack_for: dict[int, int] = field(default_factory=dict)  # command id -> ACKs left to drop (-1 all)
    #: a test fault: message id -> replies to MAV_CMD_REQUEST_MESSAGE left to drop (-1 all); the ACK still
    #: goes out, the requested message does not (as if lost on the way: a lossy link made deterministic)
    drop_reply_for: dict[int, int] = field(default_factory=dict)
    #: a test fault: message id -> sendings left to drop (-1 all), whatever sends it (a stream, a push, a
    #: reply), on every link at once
    drop_sent_for: dict[int, int] = field(default_factory=dict)

    def as_dict(self, now: float) -> dict[str, object]:
        return {
            "loss_pct": self.loss_pct,
            "latency_ms": self.latency_ms,
            "jitter_ms": self.jitter_ms,
            "blackout_remaining_s": max(0.0, self.blackout_until - now),
            "gps_loss": self.gps_loss,
            "gimbal_stuck": self.gimbal_stuck,
            "drop_ack_for": {str(k): v for k, v in self.drop_ack_for.items()},
            "drop_reply_for": {str(k): v for k, v in self.drop_reply_for.items()},
            "drop_sent_for": {str(k): v for k, v in self.drop_sent_for.items()},
        }

    def take_ack_drop(self, command: int) -> bool:
        """True if this command's ACK is to be dropped (consumes one)."""
        return _take(self.drop_ack_for, command)

    def take_reply_drop(self, message_id: int) -> bool:
        """True if this reply to a REQUEST_MESSAGE is to be dropped (consumes one)."""
        return _take(self.drop_reply_for, message_id)

    def take_send_drop(self, message_id: int) -> bool:
        """True if this sending of the message is to be dropped (consumes one)."""
        return bool(self.drop_sent_for) and _take(self.drop_sent_for, message_id)


def _take(counts: dict[int, int], key: int) -> bool:
    """One drop of ``key`` from ``counts`` (key -> drops left, -1 all), if any is left."""
    left = counts.get(key)
    if left is None:
        return False
    if left > 0:
        if left == 1:
            del counts[key]
        else:
            counts[key] = left - 1
    return True
