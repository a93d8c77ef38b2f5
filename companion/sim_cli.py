"""``ptzcov sim``: run a scenario's swarm on this machine.

Without ``--kinematic`` this is the full simulation (``companion.sim.swarm``): the vehicle models, a Zenoh
router, one companion process per drone and the operator, all on loopback. With ``--kinematic`` it is the
in-process kinematic simulation (no MAVLink, no mesh). Progress goes to stderr; with ``--json`` stdout
carries the summary object (docs/sim.md, "Summary JSON") and nothing else.
"""

from __future__ import annotations

import json
import signal
import sys
import time
from pathlib import Path
from typing import Any

import click

from companion.coverage.errors import InputError

#: ``ptzcov sim``'s exit status when every companion refused its vehicle at start-up (1: any other failure)
EXIT_NO_DRONE_FLEW = 3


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
@click.option("--autopilot", type=click.Choice(["px4", "ardupilot"]), default="px4", show_default=True,
              help="Vehicle model flavour (full simulation).")
@click.option("--speed", type=click.FloatRange(min=0.1, max=20.0), default=1.0, show_default=True,
              help="Clock scale K of every process (vehicle physics, timeouts, control rate).")
@click.option("--mesh-listen", default="tcp/127.0.0.1:7447", show_default=True,
              help="Zenoh router endpoint (any Zenoh client can attach here).")
@click.option("--base-port", default=14540, show_default=True, help="Vehicle i sends MAVLink to 127.0.0.1:base+i.")
@click.option("--local-port-base", default=24540, show_default=True, help="... from local port this+i.")
@click.option("--gcs-port", default=14550, show_default=True, help="Ground-station port (0: no GCS link).")
@click.option("--control-port", default=0, show_default=True, help="Vehicle-model control port (0: any free).")
@click.option("--sitl-param", "sitl_params", multiple=True, metavar="[DRONE:]NAME=VALUE",
              help="Autopilot parameter for every vehicle model, or with DRONE: for that drone's alone "
                   "(repeatable), e.g. MPC_TKO_SPEED=3 or 2:COM_OBL_RC_ACT=7.")
@click.option("--run-dir", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Where configurations, logs and flight records go (default ./ptzcov-runs/<name>-<time>).")
@click.option("--change-density", type=click.Path(exists=True, dir_okay=False, path_type=Path), default=None,
              help="A density JSON file the operator publishes mid-run (coverage then measured on its AOI).")
@click.option("--change-at", "change_at_s", type=click.FloatRange(min=0.0), default=30.0, show_default=True,
              help="Simulated time of --change-density (once every drone covers).")
@click.option("--mavlink-loss", "mavlink_loss_pct", type=click.FloatRange(0.0, 100.0), default=0.0,
              help="Fault: every vehicle's MAVLink links drop this percentage of datagrams, each way.")
@click.option("--mesh-loss", "mesh_loss_pct", type=click.FloatRange(0.0, 100.0), default=0.0,
              help="Fault (test-only): every companion drops this percentage of its outgoing mesh states/status.")
@click.option("--mesh-latency-ms", type=click.FloatRange(0.0, 5000.0), default=0.0,
              help="Fault (test-only): ... and delivers the others this late (simulated ms).")
@click.option("--ground-m", default=None, metavar="G[,G...]",
              help="Each drone's launch ground above the origin's (m): one for all or one per drone, e.g. 0,4,-3.")
@click.option("--amsl-bias-m", default=None, metavar="B[,B...]|random",
              help="The vehicles' GPS altitude bias (m): one for all, one per drone, or random (±3 m, seeded).")
@click.option("--home-amsl", type=click.Choice(["vehicle", "surveyed"]), default="vehicle", show_default=True,
              help="Companions take home AMSL from HOME_POSITION, or from vehicle.home_amsl_m set to each launch "
                   "point's true ground (what makes z exact under a GPS bias).")
def sim_command(
    scenario: str, kinematic: bool, as_json: bool, plot_dir: Path | None, duration_s: float,
    rate_hz: float | None, no_stop: bool, autopilot: str, speed: float, mesh_listen: str, base_port: int,
    local_port_base: int, gcs_port: int, control_port: int, sitl_params: tuple[str, ...], run_dir: Path | None,
    change_density: Path | None, change_at_s: float, mavlink_loss_pct: float, mesh_loss_pct: float,
    mesh_latency_ms: float, ground_m: str | None, amsl_bias_m: str | None, home_amsl: str,
) -> None:
    """Simulate SCENARIO (a file or a shipped name such as paper-case-2) until its target coverage or the
    time limit, and report coverage over time, separations and final states."""
    if kinematic:
        _kinematic(scenario, as_json, plot_dir, duration_s, rate_hz, no_stop)
        return
    from companion.sim.swarm import SwarmOptions, default_run_dir

    options = SwarmOptions(
        scenario=scenario, run_dir=run_dir or default_run_dir(scenario), autopilot=autopilot,
        duration_s=duration_s, speed=speed, base_port=base_port, local_port_base=local_port_base,
        gcs_port=gcs_port, control_port=control_port, mesh_listen=mesh_listen, rate_hz=rate_hz,
        stop_at_target=not no_stop, sitl_params=sitl_params, change_density=change_density,
        change_at_s=change_at_s, mavlink_loss_pct=mavlink_loss_pct, mesh_loss_pct=mesh_loss_pct,
        mesh_latency_ms=mesh_latency_ms, ground_m=ground_m, amsl_bias_m=amsl_bias_m, home_amsl=home_amsl,
    )
    _full(options, as_json, plot_dir)


def _full(options: Any, as_json: bool, plot_dir: Path | None) -> None:
    from rich.console import Console
    from rich.live import Live

    from companion.sim.procs import ProcessError
    from companion.sim.progress import refused_table, render
    from companion.sim.swarm import Swarm, SwarmRefused, refused_summary, summary

    console = Console(stderr=True)
    try:
        swarm = Swarm(options)
    except InputError as exc:
        console.print(f"[red]error:[/red] {exc}")
        sys.exit(1)
    console.print(f"mesh: {options.mesh_listen}   run: {options.run_dir}")
    previous = signal.getsignal(signal.SIGTERM)
    signal.signal(signal.SIGTERM, lambda *_: swarm.request_stop())
    live = Live(console=console, refresh_per_second=4, transient=False)

    def progress(t_s: float, area: float, drones: Any, monitor: Any) -> None:
        live.update(render(swarm.scenario.name, t_s, area, drones, monitor))

    swarm.progress = progress
    failed: str | None = None
    wall0 = time.monotonic()
    try:
        with live:
            result = swarm.run()
    except SwarmRefused as exc:  # the finally below restores SIGTERM on the way out
        console.print(refused_table(exc.drones))
        data = refused_summary(swarm.scenario, exc.drones, options.run_dir, options.mesh_listen,
                               time.monotonic() - wall0)
        (options.run_dir / "summary.json").write_text(json.dumps(data), encoding="utf-8")
        console.print(f"[red]ptzcov sim: no drone could fly:[/red] every companion refused its vehicle "
                      f"(logs in {options.run_dir / 'logs'})")
        if as_json:
            click.echo(json.dumps(data))
        sys.exit(EXIT_NO_DRONE_FLEW)
    except KeyboardInterrupt:
        failed = "interrupted"
        result = None
    except (ProcessError, InputError, OSError, ValueError) as exc:
        failed = str(exc)
        result = None
    finally:
        signal.signal(signal.SIGTERM, previous)
    if result is None:
        console.print(f"[red]ptzcov sim failed:[/red] {failed} (logs in {options.run_dir / 'logs'})")
        sys.exit(1)
    data = summary(result)
    (options.run_dir / "summary.json").write_text(json.dumps(data), encoding="utf-8")
    target = data["target"]
    console.print(
        f"{data['scenario']}: {'reached' if result.reached_target else 'did not reach'} "
        f"{f'{target:.0%}' if target is not None else 'no target'} — area coverage "
        f"{(data['final_coverage']['area'] or 0):.1%} after {data['sim_time_s']:.1f} s simulated "
        f"({data['wall_time_s']:.1f} s wall); min separation {_m(data['min_separation_m']['horizontal'])} "
        f"horizontal; {len(data['violations'])} violations"
    )
    if plot_dir is not None:
        from companion.record.plot_cli import figures_from_run

        for path in figures_from_run(options.run_dir, plot_dir):
            console.print(f"wrote {path}")
    if as_json:
        click.echo(json.dumps(data))


def _kinematic(scenario: str, as_json: bool, plot_dir: Path | None, duration_s: float, rate_hz: float | None,
               no_stop: bool) -> None:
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
