"""``ptzcov sim``: run a scenario's swarm on this machine.

Only the in-process kinematic simulation (``--kinematic``) exists so far; the full simulation (vehicle
models, companion processes, the Zenoh mesh) is a later step. Progress goes to stderr; with ``--json``
stdout carries the DESIGN §6 summary object and nothing else.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import click

from companion.coverage.errors import InputError


@click.command("sim")
@click.argument("scenario")
@click.option("--kinematic", is_flag=True, help="In-process kinematic simulation (no MAVLink, no mesh).")
@click.option("--json", "as_json", is_flag=True, help="Print the summary as one JSON object on stdout.")
@click.option("--plot", "plot_dir", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Write the paper-style figures (PNG) to this directory.")
@click.option("--duration", "duration_s", type=click.FloatRange(min=0.1), default=300.0, show_default=True,
              help="Time limit in simulated seconds.")
@click.option("--rate-hz", type=click.FloatRange(min=0.5, max=100.0), default=None,
              help="Control rate (default: the scenario's [control] rate_hz).")
@click.option("--no-stop", is_flag=True, help="Keep going after the target coverage is reached.")
def sim_command(
    scenario: str, kinematic: bool, as_json: bool, plot_dir: Path | None, duration_s: float,
    rate_hz: float | None, no_stop: bool,
) -> None:
    """Simulate SCENARIO (a file or a shipped name such as paper-case-2) until its target coverage or the
    time limit, and report coverage over time, separations and final states."""
    if not kinematic:
        click.echo(
            "ptzcov sim: the full simulation (vehicle models, companion processes, Zenoh mesh) is not built "
            "yet; run the in-process one with --kinematic",
            err=True,
        )
        sys.exit(2)
    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from companion.coverage.scenario import Scenario
    from companion.sim.kinematic import SimSettings, run_kinematic
    from companion.sim.summary import summary

    console = Console(stderr=True)
    try:
        sc = Scenario.load(scenario)
    except InputError as exc:
        console.print(f"[red]error:[/red] {exc}")
        sys.exit(1)
    settings = SimSettings(duration_s=duration_s, rate_hz=rate_hz, stop_at_target=not no_stop)
    target = sc.objective.target_coverage
    with Progress(
        TextColumn("[bold]{task.description}"), BarColumn(), TextColumn("t = {task.completed:6.1f} s"),
        TextColumn("coverage {task.fields[coverage]:6.1%}"), TimeElapsedColumn(), console=console,
        transient=False,
    ) as progress:
        task = progress.add_task(sc.name, total=duration_s, coverage=0.0)

        def report(t_s: float, area: float) -> None:
            progress.update(task, completed=t_s, coverage=area)

        result = run_kinematic(sc, settings, report)
    data = summary(result)
    outcome = "reached" if result.reached_target else "did not reach"
    target_text = f"{target:.0%}" if target is not None else "no target"
    console.print(
        f"{sc.name}: {outcome} {target_text} — area coverage {data['final_coverage']['area']:.1%} "
        f"after {result.sim_time_s:.1f} s ({result.steps} steps); min separation "
        f"{_m(data['min_separation_m']['horizontal'])} horizontal, {_m(data['min_separation_m']['3d'])} 3-D; "
        f"{len(data['violations'])} violations"
    )
    if plot_dir is not None:
        from companion.sim.figures import write_figures

        for path in write_figures(result, plot_dir):
            console.print(f"wrote {path}")
    if as_json:
        click.echo(json.dumps(data))


def _m(value: float | None) -> str:
    return "n/a" if value is None else f"{value:.1f} m"
