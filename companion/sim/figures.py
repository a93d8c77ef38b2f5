"""Paper-style figures of a simulation run (PNG, matplotlib with the Agg backend).

- ``map_2d.png``: density, area of interest, footprints and drones at the start, half-way and the end
  (the paper's Figs. 5–15 (a)), with the drones' tracks.
- ``view_3d.png``: the drones with their field-of-view pyramids over the density (the paper's (b) panels).
- ``coverage.png``: area and density-weighted coverage over time, with the target.
- ``separation.png``: every pair's horizontal distance over time and the 3-D minimum, with r (Fig. 16).
- ``states.png``: altitude, yaw, pan/tilt and focal length of every drone over time.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import shapely
from numpy.typing import NDArray
from shapely.geometry import Polygon
from shapely.geometry.base import BaseGeometry

from companion.coverage.camera import CameraState, footprint_corners
from companion.coverage.cost import Camera
from companion.coverage.outside import unclipped_footprint
from companion.sim.kinematic import SimResult

FloatArray = NDArray[np.float64]


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _colours(n: int) -> list[Any]:
    plt = _plt()
    cmap = plt.get_cmap("tab10")
    return [cmap(k % 10) for k in range(n)]


def _polygons(geometry: BaseGeometry) -> list[Polygon]:
    return [g for g in shapely.get_parts(geometry) if isinstance(g, Polygon) and not g.is_empty]


def _extent(result: SimResult, footprints: Sequence[BaseGeometry], pad: float = 0.15) -> tuple[float, ...]:
    """The part of Q where something happens (AOI, footprints, tracks), padded; never larger than Q."""
    parts: list[BaseGeometry] = [result.scenario.area_of_interest, *footprints]
    xy = np.concatenate([s[:, 0:2] for s in result.states])
    parts.append(shapely.MultiPoint(xy))
    x0, y0, x1, y1 = shapely.union_all([p for p in parts if not p.is_empty]).bounds
    span = max(x1 - x0, y1 - y0, 20.0)
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    half = span * (0.5 + pad)
    qx0, qy0, qx1, qy1 = result.scenario.region.bounds
    return max(cx - half, qx0), min(cx + half, qx1), max(cy - half, qy0), min(cy + half, qy1)


def _footprints(result: SimResult, index: int) -> dict[int, Polygon]:
    problem = result.scenario.problem
    return {
        i: problem.footprint(Camera(result.scenario.drone(i).camera, s)) for i, s in result.states_at(index).items()
    }


def _density_image(result: SimResult, extent: tuple[float, ...], n: int = 240) -> FloatArray:
    x = np.linspace(extent[0], extent[1], n)
    y = np.linspace(extent[2], extent[3], n)
    xx, yy = np.meshgrid(x, y)
    values = result.scenario.density.value(np.column_stack([xx.ravel(), yy.ravel()]))
    return np.asarray(values, dtype=float).reshape(n, n)


def plot_map_2d(result: SimResult, path: Path) -> Path:
    """Three panels: start, half-way, end — density, AOI, footprints, drones and their tracks."""
    plt = _plt()
    last = len(result.times_s) - 1
    indices = [0, last // 2, last]
    fps = [_footprints(result, k) for k in indices]
    extent = _extent(result, [f for d in fps for f in d.values()])
    image = _density_image(result, extent)
    colours = _colours(len(result.drone_ids))
    fig, axes = plt.subplots(1, 3, figsize=(16, 5.6), constrained_layout=True)
    aoi = result.scenario.area_of_interest
    mesh = None
    for ax, k, footprints in zip(axes, indices, fps, strict=True):
        mesh = ax.imshow(image, origin="lower", extent=extent, cmap="Greys", alpha=0.8)
        for poly in _polygons(aoi):
            ax.plot(*poly.exterior.xy, color="black", lw=1.2, ls="--")
        for c, drone_id in zip(colours, result.drone_ids, strict=True):
            fp = footprints[drone_id]
            for poly in _polygons(fp):
                ax.fill(*poly.exterior.xy, color=c, alpha=0.3)
                ax.plot(*poly.exterior.xy, color=c, lw=1.5)
            track = np.array([s[result.drone_ids.index(drone_id), 0:2] for s in result.states[: k + 1]])
            ax.plot(track[:, 0], track[:, 1], color=c, lw=1.0, alpha=0.8)
            ax.plot(track[-1, 0], track[-1, 1], marker="^", color=c, ms=9, mec="black", label=f"drone {drone_id}")
        ax.set_xlim(extent[0], extent[1])
        ax.set_ylim(extent[2], extent[3])
        ax.set_aspect("equal")
        ax.set_xlabel("x east (m)")
        ax.set_ylabel("y north (m)")
        ax.set_title(f"t = {result.times_s[k]:.1f} s — area coverage {result.area_coverage[k]:.1%}")
    axes[0].plot([], [], color="black", ls="--", label="area of interest (φ ≥ e⁻¹)")
    axes[0].legend(loc="upper left", fontsize=8, framealpha=0.9)
    fig.colorbar(mesh, ax=axes, shrink=0.8, label="density φ")
    fig.suptitle(f"{result.scenario.name}: footprints B_i ∩ Q (filled), drones (▲) and their tracks")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _pyramid(result: SimResult, drone_id: int, state: CameraState) -> FloatArray | None:
    """Ground corners of the FOV (4, 2); the footprint clipped to Q when a corner ray misses the ground."""
    spec = result.scenario.drone(drone_id).camera
    corners = footprint_corners(spec, state)
    if corners is not None:
        return corners
    fp = unclipped_footprint(spec, state, result.scenario.region).intersection(result.scenario.region)
    polys = _polygons(fp)
    return np.asarray(polys[0].exterior.coords)[:-1] if polys else None


def plot_view_3d(result: SimResult, path: Path) -> Path:
    """The final configuration in 3-D: drones, FOV pyramids, footprints on the density."""
    plt = _plt()
    states = result.final_states()
    fps = _footprints(result, len(result.times_s) - 1)
    extent = _extent(result, list(fps.values()), pad=0.05)
    fig = plt.figure(figsize=(9, 7.5), constrained_layout=True)
    ax = fig.add_subplot(projection="3d")
    n = 80
    x = np.linspace(extent[0], extent[1], n)
    y = np.linspace(extent[2], extent[3], n)
    xx, yy = np.meshgrid(x, y)
    phi = result.scenario.density.value(np.column_stack([xx.ravel(), yy.ravel()])).reshape(n, n)
    ax.contourf(xx, yy, phi, levels=12, zdir="z", offset=0.0, cmap="Greys", alpha=0.6)
    for c, drone_id in zip(_colours(len(result.drone_ids)), result.drone_ids, strict=True):
        s = states[drone_id]
        corners = _pyramid(result, drone_id, s)
        if corners is not None:
            for cx, cy in corners:
                ax.plot([s.x, cx], [s.y, cy], [s.z, 0.0], color=c, lw=0.9)
            ring = np.vstack([corners, corners[:1]])
            ax.plot(ring[:, 0], ring[:, 1], np.zeros(len(ring)), color=c, lw=1.2, ls=":")
        for poly in _polygons(fps[drone_id]):
            xs, ys = poly.exterior.xy
            ax.plot(xs, ys, np.zeros(len(xs)), color=c, lw=2.0)
        track = np.array([st[result.drone_ids.index(drone_id), 0:3] for st in result.states])
        ax.plot(track[:, 0], track[:, 1], track[:, 2], color=c, lw=0.8, alpha=0.6)
        ax.scatter([s.x], [s.y], [s.z], color=c, s=50, edgecolors="black", label=f"drone {drone_id}, z = {s.z:.0f} m")
    ax.set_xlim(extent[0], extent[1])
    ax.set_ylim(extent[2], extent[3])
    ax.set_zlim(0.0, max(st.z for st in states.values()) * 1.1)
    ax.set_xlabel("x east (m)")
    ax.set_ylabel("y north (m)")
    ax.set_zlabel("z up (m)")
    ax.legend(loc="upper left", fontsize=8)
    ax.set_title(
        f"{result.scenario.name} at t = {result.sim_time_s:.1f} s: FOV pyramids (lines), footprints in Q (solid), "
        "tracks", fontsize=10,
    )
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_coverage(result: SimResult, path: Path) -> Path:
    """Area and density-weighted coverage over time, with the target."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(8, 4.5), constrained_layout=True)
    ax.plot(result.times_s, np.array(result.area_coverage) * 100, label="area coverage |AOI ∩ ∪B_i| / |AOI|")
    rows = np.array(result.coverage_rows)
    if len(rows):
        ax.plot(rows[:, 0], rows[:, 2] * 100, marker=".", label="density-weighted ∫_{∪B_i} φ / ∫_Q φ")
    target = result.scenario.objective.target_coverage
    if target is not None:
        ax.axhline(target * 100, color="black", ls="--", lw=1, label=f"target {target:.0%}")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("coverage (%)")
    ax.set_ylim(0, 102)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right")
    outcome = "reached" if result.reached_target else "not reached"
    ax.set_title(f"{result.scenario.name}: coverage over time (target {outcome} at t = {result.sim_time_s:.1f} s)")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_separation(result: SimResult, path: Path) -> Path:
    """Every pair's horizontal distance and the minimum 3-D distance over time, with r (and R)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(8, 4.5), constrained_layout=True)
    horizontal = np.array(result.pair_horizontal_m)
    d3 = np.array(result.pair_3d_m)
    for k, (a, b) in enumerate(result.pairs):
        ax.plot(result.times_s, horizontal[:, k], lw=1.2, label=f"d({a},{b}) horizontal")
    if d3.size:
        ax.plot(result.times_s, d3.min(axis=1), color="black", lw=1.0, ls=":", label="minimum 3-D distance")
    av = result.scenario.avoidance
    if av is not None:
        ax.axhline(av.r_m, color="red", ls="--", lw=1, label=f"r = {av.r_m:g} m ({av.distance} avoidance)")
        ax.axhline(av.R_m, color="orange", ls="--", lw=1, label=f"R = {av.R_m:g} m")
    else:
        ax.text(0.01, 0.02, "no collision avoidance in this scenario", transform=ax.transAxes, fontsize=9)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("distance (m)")
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, ncol=2, loc="upper left")
    h_min, d_min = result.min_separation_m()
    ax.set_title(f"{result.scenario.name}: separation (min {h_min:.1f} m horizontal, {d_min:.1f} m 3-D)")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_states(result: SimResult, path: Path) -> Path:
    """Altitude, yaw, pan, tilt and focal length of every drone over time."""
    plt = _plt()
    fig, axes = plt.subplots(2, 2, figsize=(11, 6.5), sharex=True, constrained_layout=True)
    states = np.array(result.states)  # (ticks, n, 7)
    t = result.times_s
    for k, (c, drone_id) in enumerate(zip(_colours(len(result.drone_ids)), result.drone_ids, strict=True)):
        axes[0, 0].plot(t, states[:, k, 2], color=c, label=f"drone {drone_id}")
        axes[0, 1].plot(t, np.degrees(states[:, k, 3]), color=c)
        axes[1, 0].plot(t, np.degrees(states[:, k, 4]), color=c, ls="-")
        axes[1, 0].plot(t, np.degrees(states[:, k, 5]), color=c, ls="--")
        axes[1, 1].plot(t, states[:, k, 6], color=c)
    axes[0, 0].set_ylabel("altitude z (m)")
    axes[0, 1].set_ylabel("yaw ψ^r (deg)")
    axes[1, 0].set_ylabel("pan (solid), tilt (dashed) (deg)")
    axes[1, 1].set_ylabel("focal length f (mm)")
    for ax in axes.ravel():
        ax.grid(alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel("time (s)")
    axes[0, 0].legend(fontsize=8)
    y = result.scenario.objective
    what = f"Y = {y.baseline_m2_per_px:g} m²/px"
    if y.gsd_cm:
        what = f"GSD {y.gsd_cm:g} cm, Y = {y.baseline_m2_per_px:.2g} m²/px"
    fig.suptitle(f"{result.scenario.name}: drone states over time ({what})")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_figures(result: SimResult, directory: Path) -> list[Path]:
    """All figures of a run into ``directory`` (created), named ``<scenario>-<figure>.png``."""
    directory.mkdir(parents=True, exist_ok=True)
    stem = result.scenario.name
    return [
        plot_map_2d(result, directory / f"{stem}-map_2d.png"),
        plot_view_3d(result, directory / f"{stem}-view_3d.png"),
        plot_coverage(result, directory / f"{stem}-coverage.png"),
        plot_separation(result, directory / f"{stem}-separation.png"),
        plot_states(result, directory / f"{stem}-states.png"),
    ]



def plot_altitude_comparison(runs: Sequence[tuple[str, SimResult]], path: Path, title: str) -> Path:
    """Altitude of every drone and area coverage over time, for several runs (e.g. Y = 1000 vs a GSD)."""
    plt = _plt()
    fig, (ax_z, ax_c) = plt.subplots(1, 2, figsize=(12, 4.6), constrained_layout=True)
    styles = ["-", "--", ":", "-."]
    for (label, result), ls in zip(runs, styles, strict=False):
        states = np.array(result.states)
        for k, (c, drone_id) in enumerate(zip(_colours(len(result.drone_ids)), result.drone_ids, strict=True)):
            ax_z.plot(result.times_s, states[:, k, 2], color=c, ls=ls, label=f"{label}: drone {drone_id}")
        ax_c.plot(result.times_s, np.array(result.area_coverage) * 100, ls=ls, color="black", label=label)
    ceiling = runs[0][1].scenario.drones[0].limits.altitude_m[1]
    ax_z.axhline(ceiling, color="red", lw=0.8, ls="--", label=f"altitude ceiling {ceiling:g} m")
    ax_z.set_xlabel("time (s)")
    ax_z.set_ylabel("altitude z (m)")
    ax_z.legend(fontsize=8)
    ax_z.grid(alpha=0.3)
    ax_c.set_xlabel("time (s)")
    ax_c.set_ylabel("area coverage (%)")
    ax_c.set_ylim(0, 102)
    ax_c.legend(fontsize=8, loc="lower right")
    ax_c.grid(alpha=0.3)
    fig.suptitle(title)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_final_maps(runs: Sequence[tuple[str, SimResult]], path: Path, title: str) -> Path:
    """Final footprints of several runs side by side, with Q drawn and the part of each B_i outside Q
    hatched (B_i itself, not clipped)."""
    plt = _plt()
    fig, axes = plt.subplots(1, len(runs), figsize=(6.5 * len(runs), 5.2), constrained_layout=True, squeeze=False)
    for ax, (label, result) in zip(axes[0], runs, strict=True):
        sc = result.scenario
        states = result.final_states()
        whole = {i: unclipped_footprint(sc.drone(i).camera, s, sc.region) for i, s in states.items()}
        bounds = shapely.union_all([sc.region, *whole.values()]).bounds
        pad = 0.05 * max(bounds[2] - bounds[0], bounds[3] - bounds[1])
        extent = (bounds[0] - pad, bounds[2] + pad, bounds[1] - pad, bounds[3] + pad)
        image = _density_image(result, extent)
        ax.imshow(image, origin="lower", extent=extent, cmap="Greys", alpha=0.8)
        ax.plot(*sc.region.exterior.xy, color="blue", lw=2.0, label="region Q")
        outside_total = 0.0
        for c, drone_id in zip(_colours(len(result.drone_ids)), result.drone_ids, strict=True):
            s = states[drone_id]
            for poly in _polygons(whole[drone_id].intersection(sc.region)):
                ax.fill(*poly.exterior.xy, color=c, alpha=0.35)
            for poly in _polygons(whole[drone_id].difference(sc.region)):
                outside_total += poly.area
                ax.fill(*poly.exterior.xy, facecolor="none", edgecolor=c, hatch="///", lw=0.8)
            for poly in _polygons(whole[drone_id]):
                ax.plot(*poly.exterior.xy, color=c, lw=1.5)
            ax.plot(s.x, s.y, marker="^", color=c, ms=9, mec="black", label=f"drone {drone_id} (z = {s.z:.0f} m)")
        ax.fill([], [], facecolor="none", edgecolor="black", hatch="///", label="footprint outside Q")
        ax.set_xlim(extent[0], extent[1])
        ax.set_ylim(extent[2], extent[3])
        ax.set_aspect("equal")
        ax.set_xlabel("x east (m)")
        ax.set_ylabel("y north (m)")
        ax.legend(fontsize=8, loc="lower left")
        ax.set_title(
            f"{label}\ncoverage {result.area_coverage[-1]:.1%}, footprint outside Q {outside_total:.0f} m² "
            f"(t = {result.sim_time_s:.0f} s)", fontsize=10,
        )
    fig.suptitle(title)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
