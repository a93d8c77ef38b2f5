"""The run summary (the ``ptzcov sim --json`` contract, docs/sim.md "Summary JSON") from a simulation result."""

from __future__ import annotations

import math
from typing import Any

from companion.sim.kinematic import SimResult


def _round(value: float, digits: int = 4) -> float | None:
    return round(float(value), digits) if math.isfinite(value) else None


def summary(result: SimResult) -> dict[str, Any]:
    """The summary object (docs/sim.md, "Summary JSON"). ``max_setpoint_gap_s`` is the control period in the
    kinematic simulation
    (a setpoint every tick, by construction); ``min_separation_m`` values are null with a single drone."""
    rows = result.coverage_rows
    final = rows[-1] if rows else (0.0, 0.0, 0.0)
    horizontal, d3 = result.min_separation_m()
    period = 1.0 / result.rate_hz
    drones = []
    for drone_id, s in result.final_states().items():
        drones.append(
            {
                "id": drone_id,
                "final": {
                    "x": round(s.x, 3),
                    "y": round(s.y, 3),
                    "z": round(s.z, 3),
                    "yaw_deg": round(math.degrees(s.yaw_rad), 3),
                    "pan_deg": round(math.degrees(s.pan_rad), 3),
                    "tilt_deg": round(math.degrees(s.tilt_rad), 3),
                    "focal_mm": round(s.focal_mm, 4),
                },
                "tick_rate_hz": result.rate_hz,
                "max_setpoint_gap_s": round(period, 6),
            }
        )
    return {
        "scenario": result.scenario.name,
        "mode": "kinematic",
        "reached_target": result.reached_target,
        "target": result.scenario.objective.target_coverage,
        "final_coverage": {"area": _round(final[1]), "weighted": _round(final[2])},
        "coverage_over_time": [[round(t, 3), _round(a), _round(w)] for t, a, w in rows],
        "min_separation_m": {"horizontal": _round(horizontal, 3), "3d": _round(d3, 3)},
        "sim_time_s": round(result.sim_time_s, 3),
        "steps": result.steps,
        "drones": drones,
        "violations": [v.to_json() for v in result.violations.values()],
    }
