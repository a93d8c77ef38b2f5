"""Per-drone companion configurations written from one scenario (``ptzcov sim`` splits it as docs/scenario.md,
"Who holds what", says:
the operator publishes where to look, each companion's own file holds what keeps its drone safe)."""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from companion.coverage.limits import default_geofence
from companion.coverage.scenario import DroneSpec, Scenario

DEFAULT_ORIGIN = (47.397742, 8.545594, 488.0)


def toml_value(v: Any) -> str:
    """One TOML value (strings, numbers, booleans, lists, inline tables)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            raise ValueError("TOML cannot hold non-finite numbers here")
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list | tuple):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, Mapping):
        return "{" + ", ".join(f"{k} = {toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(f"cannot write {type(v).__name__} as TOML")


def to_toml(doc: Mapping[str, Mapping[str, Any]]) -> str:
    """A document of tables (one level) as TOML text."""
    out = []
    for table, items in doc.items():
        out.append(f"[{table}]")
        out.extend(f"{k} = {toml_value(v)}" for k, v in items.items() if v is not None)
        out.append("")
    return "\n".join(out)


#: above this many drones the states go out at LARGE_SWARM_STATE_RATE_HZ instead of the mesh's 10 Hz: every
#: companion receives (N − 1) × rate states, ~0.1 ms of CPU each (docs/benchmarks.md), and the controller
#: tolerates 5 Hz neighbour updates (docs/mesh.md)
LARGE_SWARM = 16
LARGE_SWARM_STATE_RATE_HZ = 5.0
#: ... and reach the companions in batches (``mesh.batches``) forwarded by the router at this rate
#: (simulated Hz): one Zenoh delivery per batch instead of one per state
LARGE_SWARM_BATCH_HZ = 10.0


def per_drone_values(option: str, text: str | None, n: int, allow_random: bool = False) -> list[float] | None:
    """``--ground-m`` / ``--amsl-bias-m``: one number for every drone or one per drone in the scenario's order
    ("0,4,-3"); ``random`` (bias only) gives None: the vehicle model draws each. Raises InputError."""
    from companion.coverage.errors import InputError

    if text is None:
        return [0.0] * n
    if allow_random and text.strip().lower() == "random":
        return None
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        raise InputError(option, text, "expected a number, or one per drone, comma-separated"
                         + (", or random" if allow_random else "")) from None
    if not all(math.isfinite(v) for v in values):
        raise InputError(option, text, "numbers must be finite")
    if len(values) == 1:
        values *= n
    if len(values) != n:
        raise InputError(option, text, f"{len(values)} values for {n} drones")
    return values


def large_swarm(scenario: Scenario) -> bool:
    return len(scenario.drones) > LARGE_SWARM


def companion_config(
    scenario: Scenario, drone: DroneSpec, *, connection: str, mesh_endpoint: str, swarm: str,
    operator_pub: Path, record_path: Path, time_scale: float, rate_hz: float | None, rank: int,
    home_amsl_m: float | None = None,
) -> dict[str, dict[str, Any]]:
    """The companion configuration of one scenario drone (a dict of TOML tables); ``home_amsl_m``: its
    launch point's surveyed ground (``vehicle.home_amsl_m``; None: HOME_POSITION's)."""
    lim = drone.limits
    origin = scenario.origin or DEFAULT_ORIGIN
    fence = default_geofence(scenario.region, lim.geofence_margin_m)
    doc: dict[str, dict[str, Any]] = {
        "drone": {"id": drone.id, "free": sorted(drone.free),
                  "keep_footprints_inside": scenario.objective.keep_footprints_inside},
        "origin": {"lat_deg": origin[0], "lon_deg": origin[1], "alt_m": origin[2]},
        "vehicle": {"connection": connection, "target_system": None, "connect_timeout_s": 30.0,
                    "home_amsl_m": home_amsl_m},
        "mesh": {"swarm": swarm, "mode": "client", "connect": [mesh_endpoint], "lease_ms": 2000,
                 "operator_public_key": str(operator_pub),
                 "state_rate_hz": LARGE_SWARM_STATE_RATE_HZ if large_swarm(scenario) else None,
                 "state_batches": True if large_swarm(scenario) else None},
        "geofence": {"polygon": [[round(x, 3), round(y, 3)] for x, y in list(fence.exterior.coords)[:-1]]},
        "limits": {
            "max_speed_m_s": lim.max_speed_m_s, "max_climb_m_s": lim.max_climb_m_s,
            "max_yaw_rate_deg_s": math.degrees(lim.max_yaw_rate_rad_s),
            "max_gimbal_rate_deg_s": math.degrees(lim.max_gimbal_rate_rad_s),
            "max_zoom_rate_mm_s": lim.max_zoom_rate_mm_s, "altitude_m": list(lim.altitude_m),
            "focal_mm": list(lim.focal_mm), "pan_deg": [math.degrees(a) for a in lim.pan_rad],
            "tilt_deg": [math.degrees(a) for a in lim.tilt_rad], "geofence_margin_m": lim.geofence_margin_m,
        },
        "control": {
            "rho": scenario.control.rho, "view_angle_gain": scenario.control.view_angle_gain_per_s,
            "max_footprint_step_m": scenario.control.max_footprint_step_m,
            "rate_hz": rate_hz or scenario.control.rate_hz, "response_time_s": scenario.control.response_time_s,
        },
        "camera": {
            "sensor_length_mm": drone.camera.sensor_length_mm, "sensor_width_mm": drone.camera.sensor_width_mm,
            "pixels_length": drone.camera.pixels_length, "pixels_width": drone.camera.pixels_width,
            "focal_range_mm": list(lim.focal_mm),
        },
        "flight": {"takeoff_altitude_m": drone.initial.z, "stagger_rank": rank},
        "record": {"path": str(record_path)},
        "log": {"level": "INFO", "format": "json"},
        "sim": {"time_scale": time_scale},
    }
    if scenario.avoidance is not None:
        av = scenario.avoidance
        doc["avoidance"] = {"r": av.r_m, "R": av.R_m, "distance": av.distance}
    return doc


def write_companion_config(path: Path, doc: Mapping[str, Mapping[str, Any]]) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(to_toml(doc), encoding="utf-8")
    return path
