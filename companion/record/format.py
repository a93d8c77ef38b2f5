"""The flight-record format: JSON lines, one object per line, each with a ``type``.

``header`` (first line): ``version`` (1), ``drone_id``, ``swarm``, ``origin`` [lat, lon, alt], ``free``,
``camera`` {sensor_length_mm, sensor_width_mm, pixels_length, pixels_width}, ``limits`` {...}, ``geofence``
[[x, y], ...], ``avoidance`` {r, R, distance} or None, ``rate_hz``, ``time_scale``, ``started_unix_s``.

``map`` (whenever an operator map is adopted): ``t`` (s since start, simulated), ``version`` [epoch,
counter], ``region`` [[x, y], ...] (as published), ``density`` (the density-file dict), ``baseline``,
``aoi_threshold``, ``target``.

``tick`` (every control tick while the controller runs): ``t``, ``state`` (``flight state name``), ``own``
[x, y, z, yaw, pan, tilt, focal] (read-back; m, rad, mm), ``vel`` [vx, vy, vz] (read-back, m/s),
``cmd`` [vx, vy, vz, yaw_rate, pan_rate, tilt_rate, focal_rate] (m/s, rad/s, mm/s), ``targets``
[pan, tilt, focal], ``neighbours`` [[id, age_s], ...] (those the controller used), ``coverage`` [ids of
those whose footprints counted], ``cost_share``, ``grad_norm``, ``limits`` [names of active limits],
``position_scale``, ``setpoint_gap_s`` (largest stream gap so far, simulated s), ``telemetry_to_setpoint_ms``
(real ms, None without receive stamps), ``dt`` (s).

``event``: ``t``, ``event`` (name), ``detail`` (str): state changes, refused maps, take-overs.

``stats`` (once a simulated second, with the status): ``t``, ``drops`` {reason: count} (mesh messages
dropped so far, docs/mesh.md), ``ticks`` and ``overruns`` of the control loop so far, ``setpoint_gap_s``,
``tick_rate_target_hz``, ``cpu_wait_share``, ``machine_cpu_busy``, ``command_resends``,
``link_loss_fraction``, ``states_superseded``, ``states_far_deferred``, ``phase_error_ms`` (each described in
docs/sim.md, "Flight records").
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

RECORD_VERSION = 1


def _clean(value: Any) -> Any:
    """JSON-safe: non-finite floats become None, tuples lists, numpy scalars floats."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_clean(v) for v in value]
    if hasattr(value, "item"):
        return _clean(value.item())
    return value


class RecordWriter:
    """Appends records to a JSON-lines file, flushing about once a second (a crash loses at most that)."""

    def __init__(self, path: str | Path, flush_every_s: float = 1.0) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f: IO[str] | None = self.path.open("a", encoding="utf-8")
        self._flush_every_s = flush_every_s
        self._last_flush = time.monotonic()
        self.count = 0

    def write(self, kind: str, **fields: Any) -> None:
        if self._f is None:
            return
        self._f.write(json.dumps(_clean({"type": kind, **fields}), separators=(",", ":")) + "\n")
        self.count += 1
        now = time.monotonic()
        if now - self._last_flush >= self._flush_every_s:
            self._f.flush()
            self._last_flush = now

    def header(self, **fields: Any) -> None:
        self.write("header", version=RECORD_VERSION, started_unix_s=time.time(), **fields)

    def close(self) -> None:
        if self._f is not None:
            self._f.close()
            self._f = None


def read_records(path: str | Path) -> Iterator[dict[str, Any]]:
    """The records of one file; a torn last line (the process was killed mid-write) is skipped."""
    with Path(path).open(encoding="utf-8") as f:
        for line in f:
            line = line.strip()
            if not line:
                continue
            try:
                rec = json.loads(line)
            except json.JSONDecodeError:
                continue
            if isinstance(rec, dict) and "type" in rec:
                yield rec
