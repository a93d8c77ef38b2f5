"""``ptzcov eval SCENARIO [--json]``: cost, gradients, footprints and coverage of one configuration."""

from __future__ import annotations

import json
import math

import click
from rich.console import Console
from rich.table import Table

from companion.coverage import STATE_VARIABLES, InputError, Scenario


@click.command("eval")
@click.argument("scenario")
@click.option("--json", "as_json", is_flag=True, help="Print the JSON object of docs/api.md on stdout.")
def eval_command(scenario: str, as_json: bool) -> None:
    """Evaluate SCENARIO (a path or a shipped name such as paper-case-2) at its drones' start states."""
    try:
        sc = Scenario.load(scenario)
        ev = sc.evaluate()
    except InputError as exc:
        raise click.ClickException(str(exc)) from None
    if as_json:
        click.echo(json.dumps(ev.to_json()))
        return
    console = Console()
    console.print(f"[bold]{sc.name}[/]  ({sc.source})")
    console.print(
        f"J = {ev.cost:.6g}   area coverage = {100 * ev.coverage['area']:.2f} %   "
        f"weighted coverage = {100 * ev.coverage['weighted']:.2f} %"
    )
    table = Table(title="∂J/∂χ per drone (per m, per rad, per mm)")
    table.add_column("drone", justify="right")
    for name in STATE_VARIABLES:
        table.add_column(name, justify="right")
    table.add_column("footprint m²", justify="right")
    for drone_id, grad in ev.gradients.items():
        table.add_row(
            str(drone_id), *(f"{g:.3g}" for g in grad), f"{ev.footprints[drone_id].area:.1f}"
        )
    console.print(table)
    for d in sc.drones:
        s = d.initial
        console.print(
            f"drone {d.id}: x={s.x:.1f} y={s.y:.1f} z={s.z:.1f} m  yaw={math.degrees(s.yaw_rad):.1f}° "
            f"pan={math.degrees(s.pan_rad):.1f}° tilt={math.degrees(s.tilt_rad):.1f}° f={s.focal_mm:.2f} mm  "
            f"free: {' '.join(v for v in STATE_VARIABLES if v in d.free)}"
        )
