"""Benchmark: one drone's cost share + gradient against the number of overlapping neighbours.

    python bench/gradient/run.py [--repeats 200]

Prints, for 0, 1, 2, 4, 6 and 8 overlapping neighbours (and each quadrature setting), the median and p90 time
of ``CoverageProblem.drone_terms`` over many runs, the median CPU time of the calling thread (much less
inflated than wall time when other processes share the cores), the number of cells, and the gradient's
largest error against central finite differences of J relative to the largest component of each variable.
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import statistics
import time

import numpy as np
from shapely.geometry import box

from companion.coverage import (
    Camera,
    CameraSpec,
    CameraState,
    CoverageProblem,
    GaussianMixture,
    GaussianTerm,
    QuadratureSettings,
)

DENSITY = GaussianMixture(
    (GaussianTerm(1.0, (0.0, 20.0), (20.0, 40.0)), GaussianTerm(1.0, (50.0, 50.0), (50.0, 20.0)))
)
STEPS = np.array([1e-2, 1e-2, 1e-2, 1e-4, 1e-4, 1e-4, 1e-3])
NEIGHBOURS = (0, 1, 2, 4, 6, 8)
SETTINGS = {
    "default (order 6/8)": QuadratureSettings(),
    "coarse (order 4/6)": QuadratureSettings(4, 6, 1.0, 1.0),
    "control (order 4/4, the companion's)": QuadratureSettings(4, 4, 1.0, 1.0),
    "fine (order 8/10)": QuadratureSettings(8, 10, 0.25, 0.25),
}


def configuration(neighbours: int) -> tuple[Camera, list[Camera]]:
    """Own camera tilted and yawed near the paper's AOI; neighbours around it, all overlapping it."""
    spec = CameraSpec()
    own = Camera(spec, CameraState(5.0, 20.0, 45.0, 0.4, 0.15, -0.1, 8.0))
    others = []
    for k in range(neighbours):
        angle = 2 * math.pi * k / max(neighbours, 1)
        others.append(
            Camera(
                spec,
                CameraState(
                    5 + 12 * math.cos(angle), 20 + 9 * math.sin(angle), 40 + 3 * k, 0.3 * k, 0.1, 0.05, 7 + k % 3
                ),
            )
        )
    return own, others


def relative_error(problem: CoverageProblem, own: Camera, others: list[Camera]) -> float:
    cams = {0: own, **{k + 1: c for k, c in enumerate(others)}}
    analytic = problem.drone_terms(own, others).gradient
    numeric = np.zeros(7)
    base = own.state.as_vector()
    for v in range(7):
        estimates = []
        for h in (STEPS[v], STEPS[v] / 2):  # central differences, one Richardson step
            values = []
            for sign in (1, -1):
                vec = base.copy()
                vec[v] += sign * h
                moved = dict(cams)
                moved[0] = Camera(own.spec, CameraState.from_vector(vec))
                values.append(problem.cost(moved))
            estimates.append((values[0] - values[1]) / (2 * h))
        numeric[v] = (4 * estimates[1] - estimates[0]) / 3
    # each variable's error relative to that variable's gradient component
    return float(np.max(np.abs(analytic - numeric) / np.maximum(np.abs(analytic), 1e-12)))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=200)
    args = parser.parse_args()
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"Python {platform.python_version()}, numpy {np.__version__}")
    print(f"repeats per row: {args.repeats} (median and p90 of single calls)\n")
    print("| quadrature | neighbours | cells | median ms | p90 ms | median CPU ms | max rel. error vs FD |")
    print("|---|---|---|---|---|---|---|")
    for label, settings in SETTINGS.items():
        problem = CoverageProblem(box(-200, -200, 200, 200), DENSITY, 1000.0, settings)
        for n in NEIGHBOURS:
            own, others = configuration(n)
            terms = problem.drone_terms(own, others)
            times, cpu = [], []
            for _ in range(args.repeats):
                c0 = time.thread_time()
                t0 = time.perf_counter()
                problem.drone_terms(own, others)
                t1 = time.perf_counter()
                cpu.append(time.thread_time() - c0)
                times.append(t1 - t0)
            times.sort()
            err = relative_error(problem, own, others)
            print(f"| {label} | {n} | {terms.cell_count} | {1e3 * statistics.median(times):.3f} | "
                  f"{1e3 * times[int(0.9 * len(times))]:.3f} | {1e3 * statistics.median(cpu):.3f} | {err:.1e} |")


if __name__ == "__main__":
    main()
