"""Message time: seconds since the Unix epoch on Zenoh's hybrid logical clock (HLC).

Every session opened by ``mesh.config`` has HLC timestamping on. A sender stamps ``t`` from its
session's HLC (``session.new_timestamp()``); a receiver computes age as its own HLC now minus ``t``.
The HLC's physical part is the host clock, and Zenoh refuses timestamps more than 500 ms ahead of
it, so on a real swarm the companions' clocks must be disciplined to GPS (chrony with the
autopilot's GPS time/PPS) — see docs/mesh.md. Ages are never computed from a receiver's local
monotonic clock against a sender's wall clock.
"""

from __future__ import annotations

import zenoh


def ts_seconds(ts: zenoh.Timestamp) -> float:
    """A Zenoh timestamp as float seconds since the Unix epoch."""
    return float(ts.get_time_as_ntp64().as_secs_f64())


def hlc_now(session: zenoh.Session) -> float:
    """The session's HLC time now, float seconds since the Unix epoch."""
    return ts_seconds(session.new_timestamp())
