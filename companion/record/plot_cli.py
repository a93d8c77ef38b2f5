"""``ptzcov plot RUN``: the paper-style figures from recorded flight records.

``RUN`` is a run directory of ``ptzcov sim`` (``records/drone-*.jsonl`` and ``scenario.toml``), or a
directory / list of companion record files from a real flight. The drones' read-back states are put on a
common time grid (the first drone's ticks, each other drone's latest record at or before), the operator map
in force (from the records' ``map`` lines, or the run's scenario) gives Q, the density and the AOI, and the
coverage is recomputed with the engine; then the same figures as the simulation's are written.
"""

from __future__ import annotations

import bisect
import math
import sys
from pathlib import Path
from typing import Any

import click
import numpy as np

from companion.coverage.camera import CameraSpec
from companion.coverage.errors import InputError
from companion.record.format import read_records


class RecordError(InputError):
    """A run directory or record file that cannot be plotted."""


def record_files(run: Path) -> list[Path]:
    """The record files of a run directory (or the file itself)."""
    if run.is_file():
        return [run]
    files = sorted((run / "records").glob("*.jsonl")) if (run / "records").is_dir() else sorted(run.glob("*.jsonl"))
    if not files:
        raise RecordError(str(run), "", "no flight records (*.jsonl) found")
    return files


Loaded = tuple[dict[int, dict[str, Any]], dict[int, list[dict[str, Any]]], dict[str, Any] | None]


def _load(files: list[Path]) -> Loaded:
    headers: dict[int, dict[str, Any]] = {}
    ticks: dict[int, list[dict[str, Any]]] = {}
    last_map: dict[str, Any] | None = None
    for f in files:
        header: dict[str, Any] | None = None
        rows: list[dict[str, Any]] = []
        for rec in read_records(f):
            kind = rec.get("type")
            if kind == "header":
                header = rec
            elif kind == "tick" and isinstance(rec.get("own"), list) and len(rec["own"]) == 7:
                rows.append(rec)
            elif kind == "map" and (last_map is None or rec.get("t", 0) >= last_map.get("t", 0)):
                last_map = rec
        if header is None:
            raise RecordError(str(f), "header", "missing: not a ptzcov flight record")
        headers[int(header["drone_id"])] = header
        ticks[int(header["drone_id"])] = rows
    return headers, ticks, last_map


def scenario_for(run: Path, headers: dict[int, dict[str, Any]], last_map: dict[str, Any] | None) -> Any:
    """The Scenario to measure against: the run's scenario.toml if present, else rebuilt from the records."""
    from companion.coverage.scenario import Scenario

    scenario_file = run / "scenario.toml" if run.is_dir() else None
    if scenario_file is not None and scenario_file.is_file():
        sc = Scenario.load(scenario_file)
        if last_map is not None:
            from companion.coverage.density_files import parse_density_table

            sc = sc.with_density(parse_density_table(last_map["density"], str(run), "density", sc.origin))
        return sc
    if last_map is None:
        raise RecordError(str(run), "map", "no operator map in the records and no scenario.toml")
    drones = []
    for i, h in sorted(headers.items()):
        drones.append({"id": i, "x": 0.0, "y": 0.0, "z": float(h["limits"]["altitude_m"][0]),
                       "camera": h["camera"], "free": h.get("free", ["x", "y", "z"])})
    data = {"name": str(run.name), "region": {"polygon": last_map["region"]}, "density": last_map["density"],
            "objective": {"baseline": last_map["baseline"], "aoi_threshold": last_map["aoi_threshold"],
                          **({"target_coverage": last_map["target"]} if last_map.get("target") else {})},
            "drone": drones}
    return Scenario.from_dict(data, str(run))


def result_from_records(run: Path) -> Any:
    """A SimResult (the simulation's result type) rebuilt from the flight records of a run."""
    from companion.coverage.avoidance import pair_distances
    from companion.coverage.cost import Camera
    from companion.coverage.coverage_rate import area_coverage
    from companion.sim.kinematic import SimResult

    headers, ticks, last_map = _load(record_files(run))
    sc = scenario_for(run, headers, last_map)
    ids = tuple(sorted(i for i in ticks if ticks[i]))
    if not ids:
        raise RecordError(str(run), "tick", "no control ticks recorded")
    times = {i: [float(r["t"]) for r in ticks[i]] for i in ids}
    t_start = max(times[i][0] for i in ids)
    grid = [t for t in times[ids[0]] if t >= t_start]
    specs = {i: CameraSpec(**headers[i]["camera"]) for i in ids}
    result = SimResult(sc, float(headers[ids[0]].get("rate_hz", 10.0)), ids)
    aoi = sc.area_of_interest
    problem = sc.problem
    next_weighted = -math.inf
    from companion.coverage.camera import CameraState

    for t in grid:
        rows = []
        for i in ids:
            k = max(0, bisect.bisect_right(times[i], t) - 1)
            rows.append([float(v) for v in ticks[i][k]["own"]])
        vec = np.array(rows)
        states = {i: CameraState.from_vector(v) for i, v in zip(ids, vec, strict=True)}
        fps = [problem.footprint(Camera(specs[i], s)) for i, s in states.items()]
        area = area_coverage(aoi, fps)
        result.times_s.append(t - t_start)
        result.states.append(vec)
        result.area_coverage.append(area)
        h, d3 = pair_distances(vec)
        result.pair_horizontal_m.append(h)
        result.pair_3d_m.append(d3)
        if t >= next_weighted:
            _, terms = problem.cost_and_gradients({i: Camera(specs[i], s) for i, s in states.items()})
            mass = problem.density_mass
            weighted = sum(tm.covered_mass for tm in terms.values()) / mass if mass > 0 else 0.0
            result.coverage_rows.append((t - t_start, area, float(weighted)))
            next_weighted = t + 1.0
    result.steps = len(grid)
    target = sc.objective.target_coverage
    result.reached_target = bool(target is not None and result.area_coverage and result.area_coverage[-1] >= target)
    return result


def figures_from_run(run: Path, out_dir: Path) -> list[Path]:
    """Write the figures of a recorded run to ``out_dir``; returns the files."""
    from companion.sim.figures import write_figures

    return write_figures(result_from_records(run), out_dir)


@click.command("plot")
@click.argument("run", type=click.Path(exists=True, path_type=Path))
@click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Output directory (default RUN/figures).")
def plot_command(run: Path, out_dir: Path | None) -> None:
    """Figures (coverage over time, map, 3-D view, separations, states) from a recorded RUN directory."""
    target = out_dir or ((run if run.is_dir() else run.parent) / "figures")
    try:
        paths = figures_from_run(run, target)
    except InputError as exc:
        click.echo(f"ptzcov plot: {exc}", err=True)
        sys.exit(1)
    for p in paths:
        click.echo(str(p))
