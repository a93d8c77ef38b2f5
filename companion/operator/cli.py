"""The operator's commands (docs/cli.md, docs/operator.md): ``density set|show``, ``view-angle set|clear``,
``start|hold|land|rtl``, ``status``. Registered in ``companion.cli``; the guide is docs/operator.md.

Every command reaches the swarm's mesh from ``--mesh/--swarm/--operator-key`` or an operator TOML
(``--config``, ``$PTZCOV_OPERATOR_CONFIG``). Exit codes: 0 ok, 1 a drone refused, 2 bad input (nothing
was sent), 3 a drone did not answer in time / no drone on the mesh, 4 the mesh could not be reached.
"""

from __future__ import annotations

import contextlib
import functools
import json
import math
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from typing import Any, TypeVar

import click
import zenoh
from rich.console import Console
from rich.live import Live
from shapely.geometry import Polygon

from companion.coverage import InputError, parse_density_table
from companion.operator import tables
from companion.operator.connect import CONFIG_ENV, DEFAULT_MESH, OperatorSettings, load_settings
from companion.operator.document import load_plan
from companion.operator.errors import (
    EXIT_INPUT,
    EXIT_MESH,
    EXIT_OK,
    EXIT_REFUSED,
    EXIT_TIMEOUT,
    OperatorError,
)
from companion.operator.fetch import fetch_density, view_angle_holders, view_angle_ids
from companion.operator.watch import DroneSnapshot, SwarmWatcher
from mesh import CommandResult, InvalidMessage, OperatorClient, keys, open_session

F = TypeVar("F", bound=Callable[..., Any])
GATHER_S = 1.5  # how long `status` listens before its snapshot (states come at ~10 Hz, status at ~1 Hz)
FLUSH_S = 0.3  # let a last put leave before the session closes
MESH_KEYS = ("mesh", "swarm", "operator_key", "config", "state_file", "timeout_s")


# ------------------------------------------------------------------------------------ plumbing
def mesh_options(f: F) -> F:
    """The connection options every operator command takes."""
    opts = [
        click.option("--mesh", "mesh", multiple=True, envvar="PTZCOV_MESH", metavar="ENDPOINT",
                     help=f"Zenoh endpoint of the swarm's mesh (repeatable) [default: {DEFAULT_MESH}]."),
        click.option("--swarm", envvar="PTZCOV_SWARM", help="Swarm name [default: default]."),
        click.option("--operator-key", type=click.Path(dir_okay=False), envvar="PTZCOV_OPERATOR_KEY",
                     help="Ed25519 private key (PEM) that signs configuration and commands."),
        click.option("--config", type=click.Path(dir_okay=False), envvar=CONFIG_ENV, metavar="FILE",
                     help=f"Operator TOML (mesh, swarm, keys, TLS, origin, defaults) [env: {CONFIG_ENV}]."),
        click.option("--state-file", type=click.Path(dir_okay=False), metavar="FILE",
                     help="Where the operator epoch is kept [default: ~/.local/state/ptzcov/]."),
        click.option("--timeout", "timeout_s", type=float, metavar="S",
                     help="Seconds to wait for acknowledgements [default: 5]."),
    ]
    for o in reversed(opts):
        f = o(f)
    return f


def _settings(kw: dict[str, Any]) -> OperatorSettings:
    m = {k: kw.pop(k) for k in MESH_KEYS}
    return load_settings(m["config"], mesh=tuple(m["mesh"]), swarm=m["swarm"], operator_key=m["operator_key"],
                         state_file=m["state_file"], timeout_s=m["timeout_s"])


def _console() -> Console:
    out = sys.stdout  # looked up per call: click's test runner swaps it
    return Console(file=out, width=None if out.isatty() else 160, highlight=False)


def _fail(message: str, code: int) -> None:
    click.echo(f"ptzcov: {message}", err=True)
    sys.exit(code)


def handle_errors(f: F) -> F:
    """Turn operator, input and mesh errors into one line on stderr and the documented exit code."""

    @functools.wraps(f)
    def wrapper(*args: Any, **kw: Any) -> Any:
        try:
            return f(*args, **kw)
        except OperatorError as exc:
            _fail(exc.message, exc.exit_code)
        except InputError as exc:
            _fail(f"refused: {exc}", EXIT_INPUT)
        except zenoh.ZError as exc:
            _fail(f"cannot reach the mesh: {exc}", EXIT_MESH)
        except KeyboardInterrupt:
            _fail("interrupted", 130)
        return None

    return wrapper  # type: ignore[return-value]


@contextlib.contextmanager
def operator_client(settings: OperatorSettings) -> Iterator[OperatorClient]:
    """An open OperatorClient (signing key loaded, epoch kept in the state file), closed on the way out."""
    sk = settings.private_key()
    state = settings.epoch_state_file()
    try:
        state.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OperatorError(f"{state}: cannot create the operator state file's folder ({exc})") from None
    op = OperatorClient(settings.mesh_config(), sk, state_file=state)
    try:
        op.open()
    except zenoh.ZError as exc:
        raise OperatorError(f"cannot reach the mesh at {', '.join(settings.endpoints)}: {exc}", EXIT_MESH) from None
    try:
        yield op
    finally:
        op.close()


@contextlib.contextmanager
def session_for(settings: OperatorSettings) -> Iterator[zenoh.Session]:
    """A plain session (reading needs no key), closed on the way out."""
    try:
        s = open_session(settings.mesh_config())
    except zenoh.ZError as exc:
        raise OperatorError(f"cannot reach the mesh at {', '.join(settings.endpoints)}: {exc}", EXIT_MESH) from None
    try:
        yield s
    finally:
        s.close()


def discover(op: OperatorClient, settings: OperatorSettings, watcher: SwarmWatcher | None = None) -> set[int]:
    """Drones whose liveliness token is visible. A query right after the session opens can come back empty
    while the router is still sending us the swarm's tokens, so an empty answer is retried for up to 2 s."""
    deadline = time.monotonic() + min(2.0, settings.timeout_s)
    while True:
        ids = op.alive_ids(timeout_s=0.5) | (watcher.alive_ids() if watcher is not None else set())
        if ids or time.monotonic() >= deadline:
            return ids
        time.sleep(0.1)


def _targets(drones: Sequence[int], all_: bool) -> None:
    if bool(drones) == bool(all_):
        raise click.UsageError("give --drone ID (repeatable) or --all")


# ------------------------------------------------------------------------------------ commands
def _action_command(action: str, summary: str) -> click.Command:
    @click.command(action, help=f"{summary}\n\nEach addressed drone acknowledges; the command is resent until it "
                                "does or --timeout passes. Exit 1 if any drone refused, 3 if any did not answer.")
    @click.option("--drone", "drones", type=click.IntRange(1, keys.MAX_DRONE_ID), multiple=True, metavar="ID",
                  help="Address this drone (repeatable).")
    @click.option("--all", "all_", is_flag=True, help="Address every drone on the mesh (cmd/all).")
    @mesh_options
    @handle_errors
    def command(drones: tuple[int, ...], all_: bool, **kw: Any) -> None:
        _targets(drones, all_)
        settings = _settings(kw)
        with operator_client(settings) as op:
            if all_:
                expect = discover(op, settings)
                if not expect:
                    raise OperatorError(f"no drone is on the mesh (swarm {settings.swarm!r} at "
                                        f"{', '.join(settings.endpoints)}): nothing to {action}", EXIT_TIMEOUT)
                results = [op.command(action, keys.ALL, expect=expect, timeout_s=settings.timeout_s)]
            else:
                with ThreadPoolExecutor(max_workers=min(8, len(drones))) as pool:
                    results = list(pool.map(
                        lambda d: op.command(action, d, timeout_s=settings.timeout_s), sorted(set(drones))))
        sys.exit(_report_acks(action, results))

    return command


def _report_acks(action: str, results: Sequence[CommandResult]) -> int:
    rows = tables.ack_rows(results)
    _console().print(tables.ack_table(action, rows))
    outcomes = {r[1] for r in rows}
    if "REFUSED" in outcomes:
        return EXIT_REFUSED
    if "NO ANSWER" in outcomes:
        return EXIT_TIMEOUT
    return EXIT_OK


start_command = _action_command("start", "Start covering: the addressed drones take the swarm's configuration "
                                         "and fly the coverage controller.")
hold_command = _action_command("hold", "Hold position (the drones stop covering and hover).")
land_command = _action_command("land", "Land, staggered in altitude so drones do not descend through each other.")
rtl_command = _action_command("rtl", "Return to launch, staggered in altitude.")


# ------------------------------------------------------------------------------------ density
@click.group("density")
def density_group() -> None:
    """Publish or render the swarm's density map (where to look)."""


@density_group.command("set")
@click.argument("file", type=click.Path(dir_okay=False))
@click.option("--scenario", metavar="SCENARIO",
              help="Take the region, objective and origin the FILE does not give from this scenario "
                   "(path or shipped name, e.g. paper-case-2).")
@click.option("--no-wait", is_flag=True, help="Publish and exit without waiting for the drones to adopt it.")
@mesh_options
@handle_errors
def density_set(file: str, scenario: str | None, no_wait: bool, **kw: Any) -> None:
    """Check FILE with the coverage engine, then sign and publish it to every drone.

    FILE is a density document (.toml: [region], [density], [objective], [origin]; a scenario file works)
    or a density map (.json, .geojson, .npy, .png; docs/density.md). A refused file is never published:
    the drones keep their current map. Then waits until every drone reports running the new version.
    """
    settings = _settings(kw)
    try:
        plan = load_plan(file, settings, scenario)
    except InputError as exc:
        raise OperatorError(f"refused: {exc}\nnothing was published; the drones keep their current map",
                            EXIT_INPUT) from None
    console = _console()
    with operator_client(settings) as op:
        watcher = SwarmWatcher(op.cfg, session=op.session).open()
        try:
            try:
                msg = op.publish_density(**plan.publish_kwargs())
            except InvalidMessage as exc:  # check_plan applies the same checks; kept as a last guard
                raise OperatorError(f"refused by the mesh's validation: {exc}; nothing was published",
                                    EXIT_INPUT) from None
            console.print(f"published density configuration {msg.version[0]}.{msg.version[1]} from {plan.source}: "
                          f"region {plan.region_area_m2:.0f} m², area of interest {plan.aoi_area_m2:.0f} m²")
            if no_wait:
                time.sleep(FLUSH_S)
                return
            code = _wait_adoption(op, watcher, msg.version, settings, console)
        finally:
            watcher.close()
    sys.exit(code)


def _wait_adoption(op: OperatorClient, watcher: SwarmWatcher, version: tuple[int, int],
                   settings: OperatorSettings, console: Console) -> int:
    expect = discover(op, settings, watcher)
    if not expect:
        console.print("[yellow]no drone is on the mesh now: nobody holds the new map once this command exits[/]")
        return EXIT_TIMEOUT
    deadline = time.monotonic() + settings.timeout_s
    status: dict[int, DroneSnapshot] = {}
    while True:
        status = {s.drone_id: s for s in watcher.snapshot()}
        done = [d for d in expect if _runs(status.get(d), version)]
        if len(done) == len(expect) or time.monotonic() >= deadline:
            break
        time.sleep(0.05)
    rows = []
    late = refused = False
    for d in sorted(expect):
        s = status.get(d)
        if _runs(s, version):
            rows.append((d, "[green]{}.{}[/]".format(*version)))
        elif s is None or s.status is None:
            late = True
            rows.append((d, "[yellow]no status before the timeout[/]"))
        else:
            refused = True
            cv = s.status.config_version
            rows.append((d, "[red]still {}[/]".format("no map" if cv is None else "{}.{}".format(*cv))))
    console.print(tables.adoption_table(version, rows))
    return EXIT_REFUSED if refused else EXIT_TIMEOUT if late else EXIT_OK


def _runs(s: DroneSnapshot | None, version: tuple[int, int]) -> bool:
    cv = None if s is None or s.status is None else s.status.config_version
    return cv is not None and tuple(cv) >= version


@density_group.command("show")
@click.option("--png", type=click.Path(dir_okay=False), metavar="FILE",
              help="Also render density, region, area of interest and footprints to this PNG.")
@click.option("--json", "as_json", is_flag=True, help="Print the configuration as JSON instead of a table.")
@mesh_options
@handle_errors
def density_show(png: str | None, as_json: bool, **kw: Any) -> None:
    """Fetch the swarm's current signed density configuration and print (or render) it.

    The signature is checked with the operator key (private, or operator_public_key in the config);
    without either it is shown marked NOT CHECKED.
    """
    settings = _settings(kw)
    pks = settings.public_keys()
    cfg = settings.mesh_config()
    with session_for(settings) as session:
        watcher = SwarmWatcher(cfg, session=session).open() if png else None
        try:
            t0 = time.monotonic()
            found = fetch_density(session, cfg, pks, timeout_s=min(2.0, settings.timeout_s))
            if found is None:
                raise OperatorError(f"no density configuration on the mesh (swarm {settings.swarm!r})"
                                    + ("" if pks else " — or none readable without the operator key"),
                                    EXIT_TIMEOUT)
            dcfg, verified = found
            states = []
            if watcher is not None:
                time.sleep(max(0.0, 1.0 - (time.monotonic() - t0)))  # a few state messages
                states = [s.state for s in watcher.snapshot() if s.state is not None]
        finally:
            if watcher is not None:
                watcher.close()
    source = f"mesh:{keys.density_key(settings.swarm)}"
    region = Polygon(dcfg.region)
    try:
        dmap = parse_density_table(dict(dcfg.density), source, "density", dcfg.origin)
        aoi = dmap.area_of_interest(region, dcfg.aoi_threshold)
    except InputError as exc:
        raise OperatorError(f"the swarm's density configuration cannot be parsed: {exc}", EXIT_REFUSED) from None
    if as_json:
        out = {**dcfg.to_wire(), "verified": verified, "aoi_area_m2": float(aoi.area)}
        click.echo(json.dumps(out))
    else:
        _console().print(tables.density_table(dcfg, verified, float(aoi.area)))
    if png:
        from companion.operator.render import render_png

        path = render_png(png, region=dcfg.region, density=dmap, aoi=aoi, states=states,
                          title="swarm {} · density {}.{}".format(settings.swarm, *dcfg.version))
        click.echo(f"wrote {path}", err=as_json)


# ------------------------------------------------------------------------------------ view angles
@click.group("view-angle")
def view_angle_group() -> None:
    """Set or clear a drone's desired view angles (eq. 27)."""


@view_angle_group.command("set")
@click.option("--drone", "drone", type=click.IntRange(1, keys.MAX_DRONE_ID), required=True, metavar="ID")
@click.option("--yaw-deg", type=float, metavar="A", help="Desired yaw ψ^r, degrees clockwise from north.")
@click.option("--pan-deg", type=float, metavar="A", help="Desired pan, degrees (positive looks forward).")
@click.option("--tilt-deg", type=float, metavar="A", help="Desired tilt, degrees (positive looks right).")
@click.option("--gain", type=float, metavar="K", help="Eq. 27's gain k, 1/s [default: the drone's own].")
@click.option("--rate-deg-s", type=float, metavar="R", help="Cap on the tracking rate, °/s.")
@mesh_options
@handle_errors
def view_angle_set(drone: int, yaw_deg: float | None, pan_deg: float | None, tilt_deg: float | None,
                   gain: float | None, rate_deg_s: float | None, **kw: Any) -> None:
    """Drive the given angles of drone ID by eq. 27 (the others stay with the gradient)."""
    if yaw_deg is None and pan_deg is None and tilt_deg is None:
        raise click.UsageError("give at least one of --yaw-deg, --pan-deg, --tilt-deg (or use view-angle clear)")
    for name, v, lim in (("--yaw-deg", yaw_deg, 720.0), ("--pan-deg", pan_deg, 180.0), ("--tilt-deg", tilt_deg, 180.0),
                         ("--gain", gain, 1e6), ("--rate-deg-s", rate_deg_s, 5000.0)):
        if v is not None and not (math.isfinite(v) and abs(v) <= lim):
            raise click.BadParameter(f"{v} is outside [-{lim}, {lim}]", param_hint=name)
        if name in ("--gain", "--rate-deg-s") and v is not None and v <= 0:
            raise click.BadParameter(f"must be positive, got {v}", param_hint=name)
    settings = _settings(kw)
    with operator_client(settings) as op:
        msg = op.set_view_angle(drone, yaw=_rad(yaw_deg), pan=_rad(pan_deg), tilt=_rad(tilt_deg),
                                rate_rad_s=_rad(rate_deg_s), gain=gain)
        code = _confirm_view_angles(op, settings, [(drone, msg.version)], "set")
    sys.exit(code)


@view_angle_group.command("clear")
@click.option("--drone", "drones", type=click.IntRange(1, keys.MAX_DRONE_ID), multiple=True, metavar="ID")
@click.option("--all", "all_", is_flag=True, help="Every drone on the mesh and every drone with view angles set.")
@mesh_options
@handle_errors
def view_angle_clear(drones: tuple[int, ...], all_: bool, **kw: Any) -> None:
    """Stop driving any angle of the addressed drones by eq. 27."""
    _targets(drones, all_)
    settings = _settings(kw)
    with operator_client(settings) as op:
        ids = set(drones)
        if all_:
            ids = discover(op, settings) | view_angle_ids(
                op.session, op.cfg, settings.public_keys(), timeout_s=min(1.0, settings.timeout_s))
            if not ids:
                click.echo("no drone on the mesh and no view angles set: nothing to clear")
                return
        published = [(d, op.clear_view_angle(d).version) for d in sorted(ids)]
        code = _confirm_view_angles(op, settings, published, "cleared")
    sys.exit(code)


def _rad(deg: float | None) -> float | None:
    return None if deg is None else math.radians(deg)


def _confirm_view_angles(op: OperatorClient, settings: OperatorSettings,
                         published: Sequence[tuple[int, tuple[int, int]]], verb: str) -> int:
    """Wait until some drone of the swarm holds (and serves) each published view angle."""
    deadline = time.monotonic() + settings.timeout_s
    alive = discover(op, settings)
    pks = settings.public_keys()
    held: dict[int, int] = {}
    while True:
        held = {d: view_angle_holders(op.session, op.cfg, d, v, pks, timeout_s=0.5) for d, v in published}
        if all(held.values()) or time.monotonic() >= deadline:
            break
        time.sleep(0.1)
    console = _console()
    code = EXIT_OK
    for d, v in published:
        note = "" if d in alive else " [yellow](drone not on the mesh now: it gets it when it joins)[/]"
        if held[d]:
            console.print(f"view angle {verb} for drone {d}: version {v[0]}.{v[1]}, held by {held[d]} drone(s){note}")
        else:
            console.print(f"[red]view angle {verb} for drone {d}: version {v[0]}.{v[1]} published, but no drone "
                          f"holds it after {settings.timeout_s:g} s[/]")
            code = EXIT_TIMEOUT
    return code


# ------------------------------------------------------------------------------------ status
@click.command("status")
@click.option("--watch", is_flag=True, help="Refresh the table live until Ctrl-C.")
@click.option("--once", is_flag=True, help="One snapshot after listening ~1.5 s (the default).")
@click.option("--json", "as_json", is_flag=True, help="One JSON snapshot on stdout instead of the table.")
@click.option("--interval", type=click.FloatRange(0.1, 60.0), default=1.0, show_default=True, metavar="S",
              help="--watch refresh period, seconds.")
@click.option("--duration", type=click.FloatRange(0.0, None), metavar="S", help="Stop --watch after S seconds.")
@mesh_options
@handle_errors
def status_command(watch: bool, once: bool, as_json: bool, interval: float, duration: float | None,
                   **kw: Any) -> None:
    """Every drone: position, yaw/pan/tilt, focal length, footprint area, link and mesh health, cost share,
    mode, the density version it runs and its message age. Exit 3 if no drone is seen."""
    if watch and (once or as_json):
        raise click.UsageError("--watch cannot be combined with --once or --json")
    settings = _settings(kw)
    cfg = settings.mesh_config()
    console = _console()
    with SwarmWatcher(cfg) as watcher:
        if not watch:
            time.sleep(GATHER_S)
            snaps = watcher.snapshot()
            if as_json:
                click.echo(json.dumps({"swarm": settings.swarm, "drones": [snapshot_json(s) for s in snaps]}))
            else:
                console.print(tables.status_table(snaps, settings.swarm))
            sys.exit(EXIT_OK if snaps else EXIT_TIMEOUT)
        end = math.inf if duration is None else time.monotonic() + duration
        with Live(tables.status_table(watcher.snapshot(), settings.swarm), console=console,
                  refresh_per_second=4) as live, contextlib.suppress(KeyboardInterrupt):
            while time.monotonic() < end:
                time.sleep(min(interval, max(0.0, end - time.monotonic())))
                live.update(tables.status_table(watcher.snapshot(), settings.swarm))


def snapshot_json(s: DroneSnapshot) -> dict[str, Any]:
    """One drone of ``status --json`` (SI units, angles in degrees as on the command line)."""
    out: dict[str, Any] = {"id": s.drone_id, "alive": s.alive, "state_age_s": s.state_age_s,
                           "status_age_s": s.status_age_s}
    if s.state is not None:
        st = s.state
        out.update(x=st.x, y=st.y, z=st.z, yaw_deg=math.degrees(st.yaw), pan_deg=math.degrees(st.pan),
                   tilt_deg=math.degrees(st.tilt), focal_mm=st.focal_mm, footprint_area_m2=tables.footprint_area_m2(s))
    if s.status is not None:
        ss = s.status
        out.update(mode=ss.mode, cost_share=ss.cost_share, gradient_norm=ss.gradient_norm, link=dict(ss.link),
                   config_version=list(ss.config_version) if ss.config_version else None, drops=ss.drops)
    return out


__all__ = [
    "density_group",
    "hold_command",
    "land_command",
    "rtl_command",
    "start_command",
    "status_command",
    "view_angle_group",
]
