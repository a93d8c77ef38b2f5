"""The live progress table of ``ptzcov sim`` (rich, on stderr): coverage, minimum separation, each drone's
state and link health."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from rich.console import Group
from rich.table import Table
from rich.text import Text


def render(name: str, t_s: float, area: float, drones: Mapping[int, Any], monitor: Any) -> Group:
    """One frame: a headline and a table with a row per drone."""
    r = monitor.result
    sep = min((float(h.min()) for h in r.pair_horizontal_m if len(h)), default=math.inf)
    target = monitor.scenario.objective.target_coverage
    head = Text(f"{name}  t = {t_s:6.1f} s  area coverage {area:6.1%}"
                + (f" (target {target:.0%})" if target is not None else "")
                + (f"  min horizontal separation {sep:.1f} m" if math.isfinite(sep) else "")
                + f"  violations {len(r.violations)}")
    table = Table(show_edge=False, pad_edge=False)
    for col in ("drone", "state", "x, y, z (m)", "yaw/pan/tilt (°)", "f (mm)", "link age (s)", "sp gap (s)",
                "tick (Hz)"):
        table.add_column(col)
    last = r.states[-1] if r.states else None
    rows = {i: k for k, i in enumerate(monitor.ids)}  # the monitored (flying) drones' rows in a sample
    for i, d in sorted(drones.items()):
        pos = ang = f = "-"
        if last is not None and i in rows:
            x, y, z, yaw, pan, tilt, focal = last[rows[i]]
            pos = f"{x:7.1f} {y:7.1f} {z:6.1f}"
            ang = f"{math.degrees(yaw):6.1f} {math.degrees(pan):6.1f} {math.degrees(tilt):6.1f}"
            f = f"{focal:5.1f}"
        link = d.link
        table.add_row(str(i), d.mode, pos, ang, f, f"{link.get('mavlink_age_s', math.nan):.2f}",
                      f"{link.get('setpoint_gap_s', math.nan):.3f}", f"{link.get('tick_rate_hz', math.nan):.1f}")
    return Group(head, table, *refusals(drones))


def refusals(drones: Mapping[int, Any]) -> list[Text]:
    """A line per drone refused at start-up, with its reason."""
    return [Text(f"drone {i} refused to fly: {d.reason}", style="red") for i, d in sorted(drones.items())
            if d.mode == "refused"]


def refused_table(drones: Mapping[int, Any]) -> Group:
    """The table when no drone could fly: each drone, its state and why."""
    table = Table(show_edge=False, pad_edge=False)
    for col in ("drone", "state", "reason"):
        table.add_column(col)
    for i, d in sorted(drones.items()):
        table.add_row(str(i), d.mode, d.reason or "")
    return Group(Text("no drone could fly", style="bold red"), table)
