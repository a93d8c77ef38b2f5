"""The companion's own configuration file (TOML): everything that keeps this drone safe, and how it connects.

``load_config(path)`` reads and checks every key before anything touches MAVLink or the mesh; an error is a
``ConfigError`` naming the file and the dotted key (``drone.toml: limits.altitude_m: ...``). Every key is
documented in ``docs/config.md``. Nothing arriving over the mesh can change what this file says
(docs/scenario.md, "Who holds what"):
the operator's region is clipped to ``geofence.polygon``.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from shapely.geometry import Polygon

from companion.coverage.camera import STATE_VARIABLES, CameraSpec
from companion.coverage.config import Avoidance, ControlGains, Limits
from companion.coverage.density_files import polygon_from_ring
from companion.coverage.errors import DensityError, InputError
from companion.coverage.fields import Fields
from companion.coverage.scenario import parse_camera, parse_limits  # the scenario's readers: same keys and checks
from companion.vehicle.connection import parse_connection_string
from companion.vehicle.errors import VehicleLinkError
from companion.vehicle.failsafe import ARDUPILOT_PARAMS as ARDUPILOT_FAILSAFE_PARAMS
from companion.vehicle.failsafe import PX4_PARAMS as PX4_FAILSAFE_PARAMS

#: [control] min_rate_hz when unset (Hz): the governor's floor
DEFAULT_MIN_RATE_HZ = 2.0


class ConfigError(InputError):
    """The companion configuration file is invalid (names the file and the key)."""


@dataclass(frozen=True)
class VehicleSettings:
    """How to reach the autopilot: a connection string (docs/vehicle.md), optional target system and key."""

    connection: str
    target_system: int | None = None
    signing_key: str | None = None
    #: the slowest the setpoint stream may go: the control tick sends a setpoint every tick, and the streamer
    #: thread sends the last command whenever 1 / this passes without one (a late tick is covered in 0.15 s)
    setpoint_rate_hz: float = 7.0
    #: refuse to fly when the autopilot's failsafe parameters would leave the drone flying uncontrolled
    check_failsafe: bool = True
    #: refused failsafe parameters to fly with anyway, each by name (docs/safety.md); never a blanket switch
    failsafe_override: tuple[str, ...] = ()
    connect_timeout_s: float = 30.0
    #: telemetry older than this (s) means the companion cannot see its vehicle: hold
    stale_telemetry_s: float = 1.0
    gimbal_component: int = 1
    camera_component: int = 100
    #: the home's altitude (m AMSL, the launch point's surveyed ground) where the vehicle's GPS altitude is
    #: not trusted: z uses it instead of HOME_POSITION.altitude (companion.vehicle.home)
    home_amsl_m: float | None = None
    #: the autopilot's MAVLink instance is shared with a ground station (mavlink-router on its one port): never
    #: turn a stream off or lower it there (docs/vehicle.md, "A dedicated instance, or a shared one")
    shared_instance: bool = False


@dataclass(frozen=True)
class FlightSettings:
    """Take-off and the staggered hand-over for land and RTL (altitudes in the swarm frame: metres above the
    origin's ground, as the altitude band)."""

    takeoff_altitude_m: float | None = None  # None: do not take off (start only when already airborne)
    stagger_base_m: float = 20.0  # land/RTL: first go to stagger_base_m + rank * stagger_step_m
    stagger_step_m: float = 5.0
    stagger_rank: int | None = None  # None: drone id - 1
    #: the mesh has been silent (no neighbour heard, no operator traffic) this long while others were known: hold
    mesh_silent_s: float = 5.0


@dataclass(frozen=True)
class CompanionConfig:
    """One drone's companion configuration (see docs/config.md for every key)."""

    source: str
    drone_id: int
    origin: tuple[float, float, float]
    vehicle: VehicleSettings
    mesh: dict[str, Any]
    geofence: Polygon
    limits: Limits
    avoidance: Avoidance | None
    gains: ControlGains
    free: frozenset[str]
    camera: CameraSpec | None  # None: read CAMERA_INFORMATION
    focal_range_mm: tuple[float, float]
    flight: FlightSettings
    keep_footprints_inside: bool = False
    record_path: str | None = None
    log_level: str = "INFO"
    log_format: str = "json"
    time_scale: float = 1.0
    mesh_loss_pct: float = 0.0  # [sim] test-only: drop this share of our outgoing mesh states/status
    mesh_latency_ms: float = 0.0  # [sim] test-only: deliver them this much later (simulated ms)
    #: [control] tick when new position telemetry arrives instead of on a fixed grid (companion.node.loop)
    tick_on_telemetry: bool = False
    #: [control] keep the fixed grid just after the position telemetry's arrival (companion.node.loop)
    lock_to_telemetry: bool = True
    #: [control] step the tick rate down (to whole fractions of rate_hz, not below min_rate_hz) while the
    #: loop keeps overrunning, and back up once it has room (companion.node.governor)
    adaptive_rate: bool = True
    min_rate_hz: float = DEFAULT_MIN_RATE_HZ
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def swarm(self) -> str:
        return str(self.mesh.get("swarm", "default"))


def load_config(path: str | Path) -> CompanionConfig:
    """Read and check a companion configuration file; raises ConfigError naming the key."""
    source = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(source, "", f"cannot be read: {exc.strerror or exc}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(source, "", f"is not valid TOML: {exc}") from None
    return parse_config(data, source)


def _bool(f: Fields, name: str, default: bool) -> bool:
    value = f.raw(name, default)
    if not isinstance(value, bool):
        raise f.fail(name, f"must be true or false, got {value!r}")
    return value


def _failsafe_override(f: Fields) -> tuple[str, ...]:
    """``failsafe_override``: a list of the checked parameters' names (an override must say what it
    overrides: ``true`` is refused, ``false`` or ``[]`` overrides nothing)."""
    value = f.raw("failsafe_override", [])
    if value is False:
        return ()
    checked = sorted({*PX4_FAILSAFE_PARAMS, *ARDUPILOT_FAILSAFE_PARAMS})
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise f.fail("failsafe_override", f"must list the parameters to override by name, e.g. [\"COM_OBL_RC_ACT\"], "
                                          f"got {value!r} (checked: {' '.join(checked)})")
    unknown = [v for v in value if v not in checked]
    if unknown:
        raise f.fail("failsafe_override", f"{unknown[0]!r} is not a checked parameter (checked: {' '.join(checked)})")
    return tuple(value)


def parse_config(data: Any, source: str = "<memory>") -> CompanionConfig:
    """Build a CompanionConfig from a parsed TOML table (same keys as the file)."""
    top = Fields(data, source, "", ConfigError)

    drone = top.sub("drone", optional=False)
    assert drone is not None
    drone_id = drone.integer("id", minimum=1)
    if drone_id > 65535:
        raise drone.fail("id", f"must be at most 65535, got {drone_id}")
    free_raw = drone.raw("free", ["x", "y", "z"])
    if not isinstance(free_raw, list) or not all(isinstance(v, str) for v in free_raw):
        raise drone.fail("free", f"must be a list of variable names, got {free_raw!r}")
    unknown = [v for v in free_raw if v not in STATE_VARIABLES]
    if unknown:
        raise drone.fail("free", f"unknown variable {unknown[0]!r} (names: {' '.join(STATE_VARIABLES)})")
    keep_inside = _bool(drone, "keep_footprints_inside", False)
    drone.done()

    of = top.sub("origin", optional=False)
    assert of is not None
    if not of.has("alt_m"):  # z is measured from it: a default would put every drone's z at its AMSL
        raise of.fail("alt_m", "is required: the swarm origin's ground altitude, m AMSL (z is the height above it)")
    origin = (of.number("lat_deg", minimum=-90, maximum=90), of.number("lon_deg", minimum=-180, maximum=180),
              of.number("alt_m", minimum=-1000, maximum=10000))
    of.done()

    vf = top.sub("vehicle", optional=False)
    assert vf is not None
    connection = vf.string("connection")
    try:
        parse_connection_string(connection)
    except (VehicleLinkError, ValueError) as exc:
        raise vf.fail("connection", str(exc)) from None
    target = vf.integer("target_system", None, minimum=1)
    if target is not None and target > 255:
        raise vf.fail("target_system", f"must be at most 255, got {target}")
    vehicle = VehicleSettings(
        connection=connection,
        target_system=target,
        signing_key=vf.string("signing_key", None),
        setpoint_rate_hz=vf.number("setpoint_rate_hz", 7.0, minimum=5.0, maximum=200.0),
        check_failsafe=_bool(vf, "check_failsafe", True),
        failsafe_override=_failsafe_override(vf),
        connect_timeout_s=vf.number("connect_timeout_s", 30.0, positive=True),
        stale_telemetry_s=vf.number("stale_telemetry_s", 1.0, positive=True, maximum=10.0),
        gimbal_component=vf.integer("gimbal_component", 1, minimum=1),
        camera_component=vf.integer("camera_component", 100, minimum=1),
        home_amsl_m=vf.number("home_amsl_m", None, minimum=-1000, maximum=10000),
        shared_instance=_bool(vf, "shared_instance", False),
    )
    vf.done()

    mesh = _mesh(top, origin)

    gf = top.sub("geofence", optional=False)
    assert gf is not None
    try:
        geofence = polygon_from_ring(gf.raw("polygon"), source, "geofence.polygon")
    except DensityError as exc:
        raise ConfigError(source, exc.key, exc.message) from None
    gf.done()

    limits = _wrap(lambda: parse_limits(top.sub("limits"), Limits()), source)

    avoidance = None
    av = top.sub("avoidance")
    if av is not None:
        avoidance = Avoidance(av.number("r", positive=True), av.number("R", positive=True),
                              av.string("distance", "horizontal", choices=("horizontal", "3d")))
        if not avoidance.R_m > avoidance.r_m:
            raise av.fail("R", f"must be larger than r ({avoidance.R_m} <= {avoidance.r_m})")
        av.done()

    gains = ControlGains()
    tick_on_telemetry, lock_to_telemetry, adaptive_rate = False, True, True
    min_rate_hz: float | None = None
    cf = top.sub("control")
    if cf is not None:
        tick_on_telemetry = _bool(cf, "tick_on_telemetry", False)
        lock_to_telemetry = _bool(cf, "lock_to_telemetry", True)
        adaptive_rate = _bool(cf, "adaptive_rate", True)
        min_rate_hz = cf.number("min_rate_hz", None, minimum=1.0, maximum=50.0)
        gains = ControlGains(
            rho=cf.number("rho", gains.rho, positive=True),
            view_angle_gain_per_s=cf.number("view_angle_gain", gains.view_angle_gain_per_s, positive=True),
            max_footprint_step_m=cf.number("max_footprint_step_m", gains.max_footprint_step_m, positive=True),
            rate_hz=cf.number("rate_hz", gains.rate_hz, minimum=1.0, maximum=50.0),
            response_time_s=cf.number("response_time_s", gains.response_time_s, minimum=0.0),
        )
        if min_rate_hz is not None and min_rate_hz > gains.rate_hz:
            raise cf.fail("min_rate_hz", f"{min_rate_hz} Hz is above rate_hz ({gains.rate_hz} Hz)")
        cf.done()
    # unset, the floor is the default's, or the rate itself for a loop slower than that
    min_rate_hz = min(DEFAULT_MIN_RATE_HZ if min_rate_hz is None else min_rate_hz, gains.rate_hz)

    camera = None
    focal_range = limits.focal_mm
    cam = top.sub("camera")
    if cam is not None:
        focal_range = cam.pair("focal_range_mm", limits.focal_mm, ordered=True)
        if focal_range[0] <= 0:
            raise cam.fail("focal_range_mm", "focal lengths must be positive")
        sizes = {k: cam.raw(k) for k in ("sensor_length_mm", "sensor_width_mm", "pixels_length", "pixels_width")
                 if cam.has(k)}
        if sizes:
            if len(sizes) != 4:
                missing = sorted({"sensor_length_mm", "sensor_width_mm", "pixels_length", "pixels_width"} - set(sizes))
                raise cam.fail(missing[0], "give all four sensor keys, or none (then CAMERA_INFORMATION is used)")
            table = Fields(sizes, source, "camera", ConfigError)
            camera = _wrap(lambda: parse_camera(table, CameraSpec(), source), source)
        cam.done()

    ff = top.sub("flight")
    flight = FlightSettings()
    if ff is not None:
        takeoff = ff.number("takeoff_altitude_m", None, positive=True)
        if takeoff is not None and not limits.altitude_m[0] <= takeoff <= limits.altitude_m[1]:
            raise ff.fail("takeoff_altitude_m", f"{takeoff} m is outside the altitude band {list(limits.altitude_m)}")
        flight = FlightSettings(
            takeoff_altitude_m=takeoff,
            stagger_base_m=ff.number("stagger_base_m", flight.stagger_base_m, positive=True),
            stagger_step_m=ff.number("stagger_step_m", flight.stagger_step_m, minimum=0.0),
            stagger_rank=ff.integer("stagger_rank", None, minimum=0),
            mesh_silent_s=ff.number("mesh_silent_s", flight.mesh_silent_s, positive=True),
        )
        ff.done()

    record_path = None
    rf = top.sub("record")
    if rf is not None:
        record_path = rf.string("path", None)
        rf.done()

    log_level, log_format = "INFO", "json"
    lf = top.sub("log")
    if lf is not None:
        log_level = lf.string("level", "INFO", choices=("DEBUG", "INFO", "WARNING", "ERROR"))
        log_format = lf.string("format", "json", choices=("json", "text"))
        lf.done()

    time_scale, mesh_loss, mesh_latency = 1.0, 0.0, 0.0
    sf = top.sub("sim")
    if sf is not None:
        time_scale = sf.number("time_scale", 1.0, minimum=0.1, maximum=20.0)
        mesh_loss = sf.number("mesh_loss_pct", 0.0, minimum=0.0, maximum=100.0)
        mesh_latency = sf.number("mesh_latency_ms", 0.0, minimum=0.0, maximum=5000.0)
        sf.done()
    top.done()
    if time_scale != 1.0:
        mesh = {**mesh, "time_scale": time_scale}
    return CompanionConfig(
        source=source, drone_id=drone_id, origin=origin, vehicle=vehicle, mesh=mesh, geofence=geofence,
        limits=limits, avoidance=avoidance, gains=gains, free=frozenset(free_raw), camera=camera,
        focal_range_mm=focal_range, flight=flight, keep_footprints_inside=keep_inside, record_path=record_path,
        log_level=log_level, log_format=log_format, time_scale=time_scale, mesh_loss_pct=mesh_loss,
        mesh_latency_ms=mesh_latency, tick_on_telemetry=tick_on_telemetry,
        lock_to_telemetry=lock_to_telemetry, adaptive_rate=adaptive_rate, min_rate_hz=min_rate_hz,
    )


def _wrap(fn: Any, source: str) -> Any:
    """Run a scenario reader, re-raising its ScenarioError as a ConfigError of this file."""
    try:
        return fn()
    except ConfigError:
        raise
    except InputError as exc:
        raise ConfigError(source, exc.key, exc.message) from None


def _mesh(top: Fields, origin: tuple[float, float, float]) -> dict[str, Any]:
    """The [mesh] table, checked by building a MeshConfig from it (errors name mesh.<key>)."""
    from mesh.config import MeshConfig

    mf = top.sub("mesh", optional=False)
    assert mf is not None
    table = dict(mf.table)
    for key in table:
        mf.raw(key)
    try:
        MeshConfig.from_dict(table)
    except (TypeError, ValueError) as exc:
        text = str(exc)
        key = next((k for k in sorted(table, key=len, reverse=True) if k in text), "")
        if "unknown mesh config keys" in text:
            key = text.split("'")[1] if "'" in text else key
        raise ConfigError(top.source, f"mesh.{key}" if key else "mesh", text) from None
    if not table.get("operator_public_key"):
        raise mf.fail("operator_public_key", "is required: without it no operator configuration is accepted")
    try:  # load it now: a key that cannot be read must stop us before any traffic, not when the mesh opens
        from mesh.signing import load_public_key

        load_public_key(str(table["operator_public_key"]))
    except (OSError, ValueError, TypeError) as exc:
        raise mf.fail("operator_public_key", f"is not a readable Ed25519 public key (PEM path or 64 hex): "
                      f"{exc}") from None
    mf.done()
    if not math.isfinite(origin[0]):  # pragma: no cover - checked above
        raise mf.fail("origin", "must be finite")
    return table
