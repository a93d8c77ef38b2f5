"""Regenerate the figures in ``docs/figures`` from real kinematic runs: ``python -m companion.sim.gallery DIR``.

The paper's four cases (each until its target), Case 4 without avoidance and with 3-D avoidance, and the
two beyond-the-paper comparisons (GSD objective vs Y = 1000; footprints kept inside Q vs not).
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

from companion.coverage.scenario import Scenario
from companion.sim.figures import plot_altitude_comparison, plot_final_maps, write_figures
from companion.sim.kinematic import SimSettings, run_kinematic

PAPER_CASES = (
    "paper-case-1",
    "paper-case-2",
    "paper-case-3",
    "paper-case-4",
    "paper-case-4-no-avoidance",
    "paper-case-4-avoid-3d",
)


#: Case 4's start proposed to the lead (a row south of the density, 32 m apart, 40–55 m): from the shipped
#: 2 × 2 grid the drones spread out and never come within r even without avoidance; from this row they
#: converge on the density, so without avoidance they pass within ~25 m (the paper's Fig. 16).
CASE_4_START = ((-48.0, -40.0, 40.0), (-16.0, -40.0, 45.0), (16.0, -40.0, 50.0), (48.0, -40.0, 55.0))


def with_start(scenario: Scenario, positions: tuple[tuple[float, float, float], ...]) -> Scenario:
    """The scenario with its drones starting at ``positions`` (x, y, z in m), in drone order."""
    drones = tuple(
        dataclasses.replace(d, initial=dataclasses.replace(d.initial, x=x, y=y, z=z))
        for d, (x, y, z) in zip(scenario.drones, positions, strict=True)
    )
    return dataclasses.replace(scenario, drones=drones)


def load_case(name: str) -> Scenario:
    """A shipped paper case, Case 4's variants with CASE_4_START."""
    sc = Scenario.load(name)
    return with_start(sc, CASE_4_START) if name.startswith("paper-case-4") else sc


def main(directory: Path, only: tuple[str, ...] = ()) -> list[Path]:
    """Run everything (or only the paper cases named) and write the PNGs; returns their paths."""
    written: list[Path] = []
    for name in only or PAPER_CASES:
        result = run_kinematic(load_case(name), SimSettings(duration_s=120.0))
        written += write_figures(result, directory)
    if only:
        return written
    endless = SimSettings(duration_s=90.0, stop_at_target=False)
    paper = run_kinematic(Scenario.load("paper-case-1"), endless)
    gsd = run_kinematic(Scenario.load("gsd-case-1"), endless)
    written.append(plot_altitude_comparison(
        [("Y = 1000 m²/px (paper)", paper), ("GSD 5 cm (Y = 2.5e-3 m²/px)", gsd)],
        directory / "gsd-comparison.png",
        "Case 1 for 90 s: with the paper's Y the drones climb to the ceiling; with a GSD requirement they stop",
    ))
    settle = SimSettings(duration_s=60.0)
    off = run_kinematic(Scenario.load("keep-inside-off"), settle)
    on = run_kinematic(Scenario.load("keep-inside"), settle)
    written.append(plot_final_maps(
        [("paper's controller (keep_footprints_inside = false)", off),
         ("keep_footprints_inside = true", on)],
        directory / "keep-inside-comparison.png",
        "Footprints kept inside Q: B_i ∖ Q penalised (hatched: the part of each footprint outside Q)",
    ))
    return written


if __name__ == "__main__":
    for p in main(Path(sys.argv[1] if len(sys.argv) > 1 else "docs/figures"), tuple(sys.argv[2:])):
        print(p)
