"""``density show --png F``: the density over the region, the area of interest, and the drones' footprints."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import shapely
from shapely.geometry import Polygon
from shapely.geometry.base import BaseGeometry

from companion.coverage import DensityMap
from mesh import DroneState

GRID = 200  # pixels per side of the density image


def render_png(path: str | Path, *, region: Sequence[tuple[float, float]], density: DensityMap,
               aoi: BaseGeometry, states: Sequence[DroneState] = (), title: str = "") -> Path:
    """Write the figure; returns the path. Coordinates are the swarm frame (x east, y north, metres)."""
    import matplotlib

    matplotlib.use("Agg")  # files only: never open a window
    import matplotlib.pyplot as plt

    q = Polygon(region)
    x0, y0, x1, y1 = q.bounds
    pad = 0.05 * max(x1 - x0, y1 - y0)
    xs = np.linspace(x0 - pad, x1 + pad, GRID)
    ys = np.linspace(y0 - pad, y1 + pad, GRID)
    gx, gy = np.meshgrid(xs, ys)
    values = density.value(np.stack([gx, gy], axis=-1))

    fig, ax = plt.subplots(figsize=(7, 6), dpi=110)
    try:
        im = ax.imshow(values, origin="lower", extent=(xs[0], xs[-1], ys[0], ys[-1]), cmap="viridis",
                       interpolation="nearest")
        fig.colorbar(im, ax=ax, label="density φ")
        rx, ry = q.exterior.xy
        ax.plot(rx, ry, color="white", lw=1.5, label="region Q")
        first = True
        for part in shapely.get_parts(aoi):
            if isinstance(part, Polygon) and not part.is_empty:
                px, py = part.exterior.xy
                ax.plot(px, py, color="orange", lw=1.2, ls="--", label="area of interest" if first else None)
                first = False
        for i, st in enumerate(states):
            fx, fy = Polygon(st.footprint).exterior.xy
            ax.fill(fx, fy, alpha=0.25, color=f"C{i % 10}", label=f"drone {st.drone_id}")
            ax.plot(st.x, st.y, marker="^", color=f"C{i % 10}")
            ax.annotate(str(st.drone_id), (st.x, st.y), textcoords="offset points", xytext=(4, 4), color="white")
        ax.set_xlabel("x east (m)")
        ax.set_ylabel("y north (m)")
        ax.set_aspect("equal")
        ax.set_title(title)
        ax.legend(loc="upper right", fontsize="small")
        out = Path(path)
        fig.savefig(out)
        return out
    finally:
        plt.close(fig)
