"""A valid companion configuration for tests (a dict of TOML tables)."""

from __future__ import annotations

from typing import Any

PUB_HEX = "11" * 32


def good_config(**overrides: dict[str, Any]) -> dict[str, dict[str, Any]]:
    doc: dict[str, dict[str, Any]] = {
        "drone": {"id": 3, "free": ["x", "y", "z", "pan", "tilt"]},
        "origin": {"lat_deg": 47.397742, "lon_deg": 8.545594, "alt_m": 488.0},
        "vehicle": {"connection": "udpin://127.0.0.1:14540"},
        "mesh": {"swarm": "alpha", "mode": "client", "connect": ["tcp/127.0.0.1:7447"],
                 "operator_public_key": PUB_HEX},
        "geofence": {"polygon": [[-220, -220], [220, -220], [220, 220], [-220, 220]]},
        "limits": {"max_speed_m_s": 5.0, "altitude_m": [5.0, 120.0]},
        "avoidance": {"r": 30.0, "R": 35.0},
        "flight": {"takeoff_altitude_m": 40.0},
    }
    for table, items in overrides.items():
        doc[table] = {**doc.get(table, {}), **items}
    return doc
