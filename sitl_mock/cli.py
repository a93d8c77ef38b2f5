"""``ptzcov sitl`` / ``python -m sitl_mock``: N simulated vehicles in one process."""

from __future__ import annotations

import asyncio
import contextlib
import math
import signal
import sys
from pathlib import Path

import click

from .config import SimConfig, VehicleConfig
from .firmware import DEFAULT_VERSION, Firmware, parse_version


def _parse_home(text: str) -> tuple[float, float, float]:
    try:
        lat, lon, alt = (float(v) for v in text.split(","))
    except ValueError as exc:
        raise click.BadParameter("expected LAT,LON,ALT (degrees, degrees, metres AMSL)") from exc
    if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
        raise click.BadParameter("latitude/longitude out of range")
    return lat, lon, alt


def _parse_spawn(text: str | None, n: int) -> list[tuple[float, float]]:
    if not text:
        # default: a row along east, 5 m apart (as PX4's multi-vehicle SITL script spaces them)
        return [(5.0 * i, 0.0) for i in range(n)]
    pts: list[tuple[float, float]] = []
    for item in text.split(";"):
        item = item.strip()
        if not item:
            continue
        try:
            x, y = (float(v) for v in item.split(","))
        except ValueError as exc:
            raise click.BadParameter(f"bad spawn point {item!r}: expected x,y") from exc
        pts.append((x, y))
    if len(pts) != n:
        raise click.BadParameter(f"--spawn has {len(pts)} points for {n} instances")
    return pts


def _per_instance(option: str, text: str | None, n: int, allow_random: bool = False) -> list[float | None]:
    """``--ground-m`` / ``--amsl-bias-m``: one number for every vehicle, or one per vehicle ("0,4,-3");
    ``random`` (bias only): drawn per boot from each vehicle's seed."""
    if text is None:
        return [0.0] * n
    if allow_random and text.strip().lower() == "random":
        return [None] * n
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        raise click.BadParameter(f"{text!r}: expected a number or one per instance, comma-separated"
                                 + (", or random" if allow_random else ""), param_hint=option) from None
    if not all(math.isfinite(v) for v in values):
        raise click.BadParameter(f"{text!r}: numbers must be finite", param_hint=option)
    if len(values) == 1:
        return [values[0]] * n
    if len(values) != n:
        raise click.BadParameter(f"{len(values)} values for {n} instances", param_hint=option)
    return list(values)


def _read_key(path: str) -> bytes:
    text = Path(path).read_text().strip()
    try:
        key = bytes.fromhex(text)
    except ValueError as exc:
        raise click.BadParameter("signing key file must hold 64 hex digits") from exc
    if len(key) != 32:
        raise click.BadParameter("signing key must be 32 bytes (64 hex digits)")
    return key


def _parse_params(items: tuple[str, ...], instances: int) -> list[dict[str, float]]:
    """Each instance's overrides: ``NAME=VALUE`` for every vehicle, ``I:NAME=VALUE`` for vehicle I alone
    (0-based, as --base-port counts; it wins over the all-vehicle one)."""
    every: dict[str, float] = {}
    own: list[dict[str, float]] = [{} for _ in range(instances)]
    for it in items:
        target, name, sep, value = None, *it.partition("=")
        if not sep:
            raise click.BadParameter(f"--param {it!r}: expected NAME=VALUE or INSTANCE:NAME=VALUE")
        if ":" in name:
            index, _, name = name.partition(":")
            if not index.strip().isdigit() or not 0 <= int(index) < instances:
                raise click.BadParameter(f"--param {it!r}: instance must be 0..{instances - 1}")
            target = int(index)
        try:
            number = float(value)
        except ValueError:
            raise click.BadParameter(f"--param {it!r}: {value!r} is not a number") from None
        (every if target is None else own[target])[name.strip().upper()] = number
    return [{**every, **mine} for mine in own]


@click.command("sitl", context_settings={"help_option_names": ["-h", "--help"]})
@click.option("--instances", "-n", default=1, show_default=True, type=click.IntRange(1, 254))
@click.option("--autopilot", type=click.Choice(["px4", "ardupilot"]), default="px4", show_default=True)
@click.option("--home", default="47.397742,8.545594,488.0", show_default=True,
              help="Swarm origin LAT,LON,ALT (deg, deg, m AMSL); --spawn is ENU about it.")
@click.option("--spawn", default=None, help='Start points "x,y;x,y;..." (m ENU about home), one per instance.')
@click.option("--speed", default=1.0, show_default=True, type=click.FloatRange(min=0.01, max=100.0),
              help="Clock scale: physics, telemetry rates and timeouts run K times faster.")
@click.option("--base-port", default=14540, show_default=True, help="Vehicle i sends to 127.0.0.1:base+i.")
@click.option("--local-port-base", default=24540, show_default=True, help="... from local port this+i.")
@click.option("--gcs-port", default=14550, show_default=True, help="Ground-station port (0: no GCS link).")
@click.option("--gcs-local-port-base", default=18570, show_default=True, help="GCS link i sends from this+i.")
@click.option("--gcs-shared", is_flag=True,
              help="The ground station shares the companion's MAVLink instance (one stream table), as behind "
                   "mavlink-router; without it each has its own instance.")
@click.option("--firmware-version", default=None, metavar="X.Y.Z",
              help="The autopilot release (AUTOPILOT_VERSION; whether it can sign). Default: PX4 "
                   f"{'.'.join(map(str, DEFAULT_VERSION['px4']))}, ArduPilot "
                   f"{'.'.join(map(str, DEFAULT_VERSION['ardupilot']))}.")
@click.option("--signing-key", type=click.Path(exists=True, dir_okay=False), default=None,
              help="File with a 32-byte MAVLink 2 signing key as hex, provisioned on every vehicle: a release with "
                   "signing signs all and accepts only signed; PX4 before 1.17 has none and ignores it.")
@click.option("--control-port", default=0, show_default=True, help="JSON/UDP test control port (0: off).")
@click.option("--truth", "truth_path", type=click.Path(dir_okay=False), default=None,
              help="Append ground truth as JSON lines to this file.")
@click.option("--truth-rate", default=10.0, show_default=True, help="Truth records per sim second per vehicle.")
@click.option("--loss", "loss_pct", default=0.0, show_default=True, help="Packet loss %, each direction.")
@click.option("--latency-ms", default=0.0, show_default=True, help="Added one-way latency.")
@click.option("--jitter-ms", default=0.0, show_default=True, help="Added uniform random latency 0..J.")
@click.option("--camera-range-zoom-only", is_flag=True, help="Refuse ZOOM_TYPE_FOCAL_LENGTH (RANGE works).")
@click.option("--camera-proxy", is_flag=True,
              help="The autopilot also serves the camera as camera_device_id 1 (besides comp 100).")
@click.option("--focal-range", default="1,100", show_default=True, help="MIN,MAX focal length (mm).")
@click.option("--param", "params", multiple=True,
              help="Override an autopilot parameter: NAME=VALUE (every vehicle) or I:NAME=VALUE (vehicle I, 0-based).")
@click.option("--wind", default="0,0", show_default=True, help="Wind N,E (m/s).")
@click.option("--position-noise", default=0.0, show_default=True, help="1-sigma noise on reported positions (m).")
@click.option("--rc", type=click.Choice(["absent", "present"]), default="absent", show_default=True,
              help="A transmitter: absent (flown by the companion alone) or present (a pilot's, bound and on).")
@click.option("--rc-throttle", default=0.5, show_default=True, type=click.FloatRange(0.0, 1.0),
              help="The transmitter's throttle stick, 0 (down) .. 1 (up); 0.5 is centred.")
@click.option("--ground-m", default=None, help="Ground height of each vehicle's launch point above the origin's "
              "(m): one for all or one per instance, e.g. 0,4,-3.")
@click.option("--amsl-bias-m", default=None, help="GPS altitude bias in every reported AMSL value (m): one for all, "
              "one per instance, or 'random' (±3 m per boot, seeded).")
def sitl(instances: int, autopilot: str, home: str, spawn: str | None, speed: float, base_port: int,
         local_port_base: int, gcs_port: int, gcs_local_port_base: int, gcs_shared: bool,
         firmware_version: str | None,
         signing_key: str | None,
         control_port: int, truth_path: str | None, truth_rate: float, loss_pct: float, latency_ms: float,
         jitter_ms: float, camera_range_zoom_only: bool, camera_proxy: bool, focal_range: str, params: tuple[str, ...],
         wind: str, position_noise: float, rc: str, rc_throttle: float, ground_m: str | None,
         amsl_bias_m: str | None) -> None:
    """The MAVLink vehicle model: N PX4- or ArduPilot-flavoured multicopters with gimbal and camera.

    Prints one line "READY ..." on stdout when every vehicle's sockets are bound; stops on SIGINT/SIGTERM.
    """
    from .config import CameraConfig
    from .simulator import Simulator

    lat, lon, alt = _parse_home(home)
    points = _parse_spawn(spawn, instances)
    fmin, fmax = (float(v) for v in focal_range.split(","))
    wn, we = (float(v) for v in wind.split(","))
    overrides = _parse_params(params, instances)
    key = _read_key(signing_key) if signing_key else None
    if firmware_version is not None:
        try:
            parse_version(firmware_version)
        except ValueError as exc:
            raise click.BadParameter(str(exc), param_hint="--firmware-version") from None
    firmware = Firmware.of(autopilot, firmware_version)
    if key is not None and not firmware.has_signing:
        click.echo(f"sitl_mock: {firmware.name} has no MAVLink signing: --signing-key ignored (sends unsigned, "
                   "takes every frame unchecked)", err=True)
    grounds = _per_instance("--ground-m", ground_m, instances)
    biases = _per_instance("--amsl-bias-m", amsl_bias_m, instances, allow_random=True)
    configs = []
    for i in range(instances):
        cam = CameraConfig(focal_min_mm=fmin, focal_max_mm=fmax, focal_length_zoom=not camera_range_zoom_only)
        cam.focal_mm = min(max(cam.focal_mm, fmin), fmax)
        configs.append(VehicleConfig(
            instance=i, autopilot=autopilot, firmware_version=firmware_version,  # type: ignore[arg-type]
            home_lat_deg=lat, home_lon_deg=lon, home_alt_m=alt,
            spawn_e_m=points[i][0], spawn_n_m=points[i][1],
            target_port=base_port + i, local_port=local_port_base + i if local_port_base else 0,
            gcs_port=gcs_port, gcs_shared=gcs_shared,
            gcs_local_port=gcs_local_port_base + i if gcs_port and gcs_local_port_base else 0,
            camera=cam, camera_proxy=camera_proxy, params=overrides[i], wind_ne_m_s=(wn, we),
            position_noise_m=position_noise, rc_present=rc == "present", rc_throttle=rc_throttle,
            ground_m=float(grounds[i] or 0.0), amsl_bias_m=biases[i],
            loss_pct=loss_pct, latency_ms=latency_ms, jitter_ms=jitter_ms))
    try:
        sim_cfg = SimConfig(speed=speed, control_port=control_port, truth_path=truth_path,
                            truth_rate_hz=truth_rate, signing_key=key)
        simulator = Simulator(configs, sim_cfg)
    except (ValueError, KeyError) as exc:
        raise click.UsageError(str(exc)) from exc

    def ready() -> None:
        ports = ",".join(str(base_port + i) for i in range(instances))
        print(f"READY instances={instances} autopilot={autopilot} ports={ports} gcs={gcs_port} "
              f"control={simulator.control_port} speed={speed:g}", flush=True)

    async def main() -> None:
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            with contextlib.suppress(NotImplementedError):
                loop.add_signal_handler(sig, simulator.stop)
        await simulator.run(on_ready=ready)

    try:
        asyncio.run(main())
    except OSError as exc:
        click.echo(f"sitl_mock: {exc}", err=True)
        sys.exit(1)
    click.echo("sitl_mock: stopped", err=True)
