"""The mesh key space (docs/mesh.md, "Key space") — build and parse key expressions.

```
ptzcov/<swarm>/drone/<id>/state          DroneState, unsigned, ~10 Hz
ptzcov/<swarm>/states                    batches of the newest states (mesh.batches; large local swarms)
ptzcov/<swarm>/drone/<id>/alive          liveliness token (no payload)
ptzcov/<swarm>/drone/<id>/status         DroneStatus, unsigned, ~1 Hz
ptzcov/<swarm>/drone/<id>/ack            Ack, unsigned
ptzcov/<swarm>/config/density            DensityConfig, operator-signed, served by every drone
ptzcov/<swarm>/config/view_angle/<id>    ViewAngleConfig, operator-signed, served by every drone
ptzcov/<swarm>/cmd/<id>  |  cmd/all      Command, operator-signed
```

`<swarm>` matches ``[A-Za-z0-9_-]{1,32}``; `<id>` is a decimal drone id in ``[1, 65535]``.
"""

from __future__ import annotations

import functools
import re
from dataclasses import dataclass

PREFIX = "ptzcov"
SWARM_RE = re.compile(r"^[A-Za-z0-9_-]{1,32}$")
MAX_DRONE_ID = 65535
ALL = "all"


def check_swarm(swarm: str) -> str:
    """Return `swarm` if it is a valid swarm name, else raise ValueError."""
    if not isinstance(swarm, str) or not SWARM_RE.match(swarm):
        raise ValueError(f"invalid swarm name {swarm!r}: expected [A-Za-z0-9_-]{{1,32}}")
    return swarm


def check_drone_id(drone_id: int) -> int:
    """Return `drone_id` if it is a valid drone id (int in [1, 65535]), else raise ValueError."""
    if isinstance(drone_id, bool) or not isinstance(drone_id, int) or not 1 <= drone_id <= MAX_DRONE_ID:
        raise ValueError(f"invalid drone id {drone_id!r}: expected an int in [1, {MAX_DRONE_ID}]")
    return drone_id


def swarm_root(swarm: str) -> str:
    return f"{PREFIX}/{check_swarm(swarm)}"


def drone_key(swarm: str, drone_id: int, leaf: str) -> str:
    return f"{swarm_root(swarm)}/drone/{check_drone_id(drone_id)}/{leaf}"


def state_key(swarm: str, drone_id: int) -> str:
    return drone_key(swarm, drone_id, "state")


def states_key(swarm: str) -> str:
    """Batches of every drone's newest state (``mesh.batches``)."""
    return f"{swarm_root(swarm)}/states"


def alive_key(swarm: str, drone_id: int) -> str:
    return drone_key(swarm, drone_id, "alive")


def status_key(swarm: str, drone_id: int) -> str:
    return drone_key(swarm, drone_id, "status")


def ack_key(swarm: str, drone_id: int) -> str:
    return drone_key(swarm, drone_id, "ack")


def density_key(swarm: str) -> str:
    return f"{swarm_root(swarm)}/config/density"


def view_angle_key(swarm: str, drone_id: int) -> str:
    return f"{swarm_root(swarm)}/config/view_angle/{check_drone_id(drone_id)}"


def cmd_key(swarm: str, target: int | str) -> str:
    if target == ALL:
        return f"{swarm_root(swarm)}/cmd/{ALL}"
    assert isinstance(target, int)
    return f"{swarm_root(swarm)}/cmd/{check_drone_id(target)}"


@dataclass(frozen=True)
class ParsedKey:
    """A key expression split into its parts. `drone_id` is None for `config/density` and `cmd/all`."""

    swarm: str
    kind: str  # state | alive | status | ack | density | view_angle | cmd | states
    drone_id: int | None


_DRONE_RE = re.compile(r"^ptzcov/([A-Za-z0-9_-]{1,32})/drone/([1-9][0-9]{0,4})/(state|alive|status|ack)$")
_VIEW_RE = re.compile(r"^ptzcov/([A-Za-z0-9_-]{1,32})/config/view_angle/([1-9][0-9]{0,4})$")
_DENSITY_RE = re.compile(r"^ptzcov/([A-Za-z0-9_-]{1,32})/config/density$")
_STATES_RE = re.compile(r"^ptzcov/([A-Za-z0-9_-]{1,32})/states$")
_CMD_RE = re.compile(r"^ptzcov/([A-Za-z0-9_-]{1,32})/cmd/(all|[1-9][0-9]{0,4})$")


def parse_key(key: str) -> ParsedKey | None:
    """Parse a concrete key of the key space; None if it is not one of ours. The last few thousand
    answers are remembered: a swarm's keys repeat (every neighbour state arrives on one of N keys)."""
    return _parse_key_cached(key) if len(key) <= MAX_CACHED_KEY else _parse_key(key)


#: keys longer than this are parsed every time (ours are far shorter; a hostile sender cannot fill the
#: cache with long strings)
MAX_CACHED_KEY = 96


@functools.lru_cache(maxsize=4096)
def _parse_key_cached(key: str) -> ParsedKey | None:
    return _parse_key(key)


def _parse_key(key: str) -> ParsedKey | None:
    m = _DRONE_RE.match(key)
    if m:
        did = int(m.group(2))
        return ParsedKey(m.group(1), m.group(3), did) if did <= MAX_DRONE_ID else None
    m = _VIEW_RE.match(key)
    if m:
        did = int(m.group(2))
        return ParsedKey(m.group(1), "view_angle", did) if did <= MAX_DRONE_ID else None
    m = _DENSITY_RE.match(key)
    if m:
        return ParsedKey(m.group(1), "density", None)
    m = _STATES_RE.match(key)
    if m:
        return ParsedKey(m.group(1), "states", None)
    m = _CMD_RE.match(key)
    if m:
        tgt = m.group(2)
        if tgt == ALL:
            return ParsedKey(m.group(1), "cmd", None)
        did = int(tgt)
        return ParsedKey(m.group(1), "cmd", did) if did <= MAX_DRONE_ID else None
    return None
