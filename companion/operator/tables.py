"""Rich tables for the operator: command acks, swarm status, density adoption and configuration."""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from datetime import UTC, datetime

from rich.table import Table
from shapely.geometry import Polygon

from companion.operator.document import describe
from companion.operator.watch import DroneSnapshot
from mesh import CommandResult, DensityConfig

STALE_AFTER_S = 1.0  # a state older than this is shown in red (the neighbours' quiet_after_s)
MESH_LINK_KEYS = ("neighbours",)  # DroneStatus.link entries shown under "mesh" rather than "link"


def _dash(v: object | None, fmt: str = "{}") -> str:
    return "—" if v is None else fmt.format(v)


def ack_rows(results: Iterable[CommandResult]) -> list[tuple[int, str, str]]:
    """(drone id, outcome, detail) per addressed drone; outcome is accepted | REFUSED | NO ANSWER."""
    rows: list[tuple[int, str, str]] = []
    for res in results:
        for d, a in sorted(res.acks.items()):
            rows.append((d, "accepted" if a.accepted else "REFUSED", a.detail))
        for d in sorted(res.missing):
            rows.append((d, "NO ANSWER", "no acknowledgement before the timeout"))
    return sorted(rows)


def ack_table(action: str, rows: Sequence[tuple[int, str, str]]) -> Table:
    """One row per addressed drone."""
    t = Table(title=f"{action}: acknowledgements")
    t.add_column("drone", justify="right")
    t.add_column("result")
    t.add_column("detail")
    style = {"accepted": "green", "REFUSED": "bold red", "NO ANSWER": "bold yellow"}
    for d, outcome, detail in rows:
        t.add_row(str(d), f"[{style[outcome]}]{outcome}[/]", detail)
    return t


def footprint_area_m2(snap: DroneSnapshot) -> float | None:
    """Area of the drone's published footprint B_i ∩ Q, m²."""
    return None if snap.state is None else float(Polygon(snap.state.footprint).area)


def _link(link: Mapping[str, float]) -> str:
    parts = [f"{k}={v:.3g}" for k, v in sorted(link.items()) if k not in MESH_LINK_KEYS]
    return " ".join(parts) if parts else "—"


def status_table(snaps: Sequence[DroneSnapshot], swarm: str) -> Table:
    """Each drone: position, angles, focal length, footprint area, link and mesh health, cost share,
    mode, configuration version and message age."""
    t = Table(title=f"swarm {swarm}: {len(snaps)} drone(s)")
    for name, just in (("drone", "right"), ("mode", "left"), ("x, y, z (m)", "right"),
                       ("yaw/pan/tilt (°)", "right"), ("f (mm)", "right"), ("footprint (m²)", "right"),
                       ("link", "left"), ("mesh", "left"), ("cost share", "right"), ("map", "left"),
                       ("age (s)", "right")):
        t.add_column(name, justify=just)  # type: ignore[arg-type]
    for s in snaps:
        st, ss = s.state, s.status
        pos = "—" if st is None else f"{st.x:.1f}, {st.y:.1f}, {st.z:.1f}"
        ang = "—" if st is None else "/".join(f"{math.degrees(a):.1f}" for a in (st.yaw, st.pan, st.tilt))
        mesh = "[green]alive[/]" if s.alive else "[red]no token[/]"
        if ss is not None:
            if "neighbours" in ss.link:
                mesh += f" nb={ss.link['neighbours']:.0f}"
            mesh += f" drops={ss.drops}"
        age = s.state_age_s
        age_txt = "—" if age is None else (f"[red]{age:.2f}[/]" if age > STALE_AFTER_S else f"{age:.2f}")
        t.add_row(
            str(s.drone_id), "—" if ss is None else ss.mode, pos, ang,
            "—" if st is None else f"{st.focal_mm:.1f}", _dash(footprint_area_m2(s), "{:.0f}"),
            "—" if ss is None else _link(ss.link), mesh, "—" if ss is None else f"{ss.cost_share:.4g}",
            "—" if ss is None or ss.config_version is None else "{}.{}".format(*ss.config_version),
            age_txt,
        )
    return t


def adoption_table(version: tuple[int, int], rows: Sequence[tuple[int, str]]) -> Table:
    """Which drones run the published density configuration."""
    t = Table(title="density configuration {}.{}: adoption".format(*version))
    t.add_column("drone", justify="right")
    t.add_column("runs")
    for d, what in rows:
        t.add_row(str(d), what)
    return t


def density_table(cfg: DensityConfig, verified: bool, aoi_area_m2: float | None) -> Table:
    """The current density configuration, key by key."""
    t = Table(title="density configuration {}.{}".format(*cfg.version), show_header=False)
    t.add_column("key")
    t.add_column("value")
    when = datetime.fromtimestamp(cfg.t, UTC).strftime("%Y-%m-%d %H:%M:%S UTC")
    t.add_row("signature", "[green]verified[/]" if verified else "[bold red]NOT CHECKED (no operator key)[/]")
    t.add_row("published", when)
    t.add_row("origin", f"lat {cfg.origin[0]:.7f}°, lon {cfg.origin[1]:.7f}°, alt {cfg.origin[2]:.2f} m")
    region = Polygon(cfg.region)
    t.add_row("region", f"{len(cfg.region)} vertices, {region.area:.0f} m², bounds "
                        + ", ".join(f"{b:.1f}" for b in region.bounds))
    t.add_row("density", describe(cfg.density))
    for i, g in enumerate(cfg.density.get("gaussian", [])):
        t.add_row(f"  gaussian[{i}]", f"weight {g['weight']}, center {g['center']}, scale {g['scale']}")
    t.add_row("objective", f"baseline Y = {cfg.baseline} m²/px" if cfg.baseline is not None
              else f"gsd = {cfg.gsd_cm} cm")
    t.add_row("aoi_threshold", f"{cfg.aoi_threshold:g}")
    t.add_row("area of interest", _dash(aoi_area_m2, "{:.0f} m²"))
    t.add_row("target_coverage", _dash(cfg.target_coverage))
    return t
