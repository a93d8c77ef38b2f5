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

    def as_dict(self, now: float) -> dict[str, object]:
        return {
            "loss_pct": self.loss_pct,
            "latency_ms": self.latency_ms,
            "jitter_ms": self.jitter_ms,
            "blackout_remaining_s": max(0.0, self.blackout_until - now),
            "gps_loss": self.gps_loss,
            "gimbal_stuck": self.gimbal_stuck,
            "drop_ack_for": {str(k): v for k, v in self.drop_ack_for.items()},
        }

    def take_ack_drop(self, command: int) -> bool:
        """True if this command's ACK is to be dropped (consumes one)."""
        left = self.drop_ack_for.get(command)
        if left is None:
            return False
        if left > 0:
            if left == 1:
                del self.drop_ack_for[command]
            else:
                self.drop_ack_for[command] = left - 1
        return True
