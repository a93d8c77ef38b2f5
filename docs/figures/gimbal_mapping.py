"""Generate docs/figures/gimbal_mapping.png: what the paper's pan and tilt do to the footprint on a drone.

Run: ``python docs/figures/gimbal_mapping.py`` (writes the PNG next to this script).
"""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from companion.coverage.camera import CameraSpec, CameraState, footprint_corners
from gimbal.mapping import gimbal_quaternion, joints_from_quaternion

SPEC = CameraSpec()
CASES = [  # (label, pan deg, tilt deg, colour)
    ("nadir: pan 0, tilt 0", 0, 0, "tab:blue"),
    ("pan +30° (view forward)", 30, 0, "tab:green"),
    ("tilt +30° (view right)", 0, 30, "tab:orange"),
    ("pan +25°, tilt −25°", 25, -25, "tab:purple"),
]


def panel(ax: plt.Axes, heading_deg: float) -> None:
    h = math.radians(heading_deg)
    for label, pan, tilt, colour in CASES:
        c = footprint_corners(SPEC, CameraState(0, 0, 40, h, math.radians(pan), math.radians(tilt), 8.0))
        if c is None:
            continue
        yaw, roll, pitch = (
            math.degrees(a) for a in joints_from_quaternion(gimbal_quaternion(math.radians(pan), math.radians(tilt)))
        )
        ax.fill(
            c[:, 0],
            c[:, 1],
            alpha=0.25,
            color=colour,
            label=f"{label}\n  joints yaw {yaw:.0f}°, roll {roll:.0f}°, pitch {pitch:.0f}°",
        )
        ax.plot(*c[[0, 1]].T, color=colour, lw=3)  # image top edge
    nose = (math.sin(h) * 12, math.cos(h) * 12)
    ax.annotate("", xy=nose, xytext=(0, 0), arrowprops={"arrowstyle": "->", "lw": 2})
    ax.plot(0, 0, "k^", ms=10)
    ax.set_title(f"heading {heading_deg:.0f}° (= paper yaw ψ), 40 m, f = 8 mm")
    ax.set_xlabel("x east (m)")
    ax.set_ylabel("y north (m)")
    ax.set_aspect("equal")
    ax.grid(True, alpha=0.3)


def main() -> None:
    fig, axes = plt.subplots(1, 2, figsize=(13, 6.5))
    panel(axes[0], 0.0)
    panel(axes[1], 60.0)
    axes[0].legend(loc="lower left", fontsize=7)
    fig.suptitle(
        "Paper (yaw, pan, tilt) on a drone: arrow = nose, thick edge = image top; "
        "gimbal joints yaw-roll-pitch (yaw-follow)"
    )
    fig.tight_layout()
    out = Path(__file__).with_name("gimbal_mapping.png")
    fig.savefig(out, dpi=90)
    print(out)


if __name__ == "__main__":
    main()
