"""The full simulation: vehicle models, a Zenoh router, one companion process per drone, and the operator.

``run_swarm(options, progress)`` starts (each a subprocess by exec, waited for by its READY line; the first two
side by side, the companions once both are ready):

1. ``python -m sitl_mock`` with one vehicle per drone, spawned under the drone's initial (x, y), on the
   ports of docs/cli.md "Ports" (or the ones given), with a control port for ground truth;
2. ``python -m mesh.router --listen <mesh_listen>`` (its endpoint is printed);
3. ``ptzcov companion --config <run>/config/drone-<id>.toml`` per drone (configurations written from the
   scenario: ``companion.sim.configs``);

then, in this process, the operator (``mesh.OperatorClient``): it publishes the scenario's density
configuration and view angles, and commands ``start`` once every companion is alive. The companions arm,
take off to their initial altitudes and cover. The monitor samples the vehicles' ground truth until the
target coverage (once every drone covers) or the time limit. Every child is stopped by pid at the end, also
on Ctrl-C or failure.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import threading
import time
import tomllib
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from companion.coverage.density_files import load_density_file
from companion.coverage.errors import InputError
from companion.coverage.scenario import Scenario, resolve_scenario_path
from companion.sim.configs import (
    DEFAULT_ORIGIN,
    LARGE_SWARM_BATCH_HZ,
    companion_config,
    large_swarm,
    per_drone_values,
    write_companion_config,
)
from companion.sim.monitor import MONITOR_TRUTH_FIELDS, Monitor
from companion.sim.procs import Child, ProcessError, python_argv, stop_all

#: ``ptzcov companion``'s exit status when the start-up check refused its vehicle's failsafe parameters
#: (companion.node.app.EXIT_REFUSED, not imported: this module starts companions, it does not run one)
COMPANION_EXIT_REFUSED = 3

#: The companions run at this nice level, the vehicle model, the router and the monitor at the caller's. On
#: a saturated machine (32 drones on 2 cores) the simulated world must not starve: at equal priority the
#: vehicle model got a 1/35 share, fell behind on its UDP input and flew setpoints seconds old (drones came
#: to 3 m of each other with r = 20 m while their companions commanded zero). Real autopilots have their
#: own processors; an overloaded companion should show up as slow ticks, not as a slow world.
COMPANION_NICE = 10

SWARM = "sim"


#: the parameters of a vehicle flown without a transmitter (docs/vehicle.md)
NO_TRANSMITTER_PARAMS: dict[str, tuple[str, ...]] = {"ardupilot": ("FS_THR_ENABLE=0",)}


@dataclass
class SwarmOptions:
    """How to run the full simulation (ports as docs/cli.md "Ports" unless given)."""

    scenario: str
    run_dir: Path
    autopilot: str = "px4"
    duration_s: float = 300.0
    speed: float = 1.0
    base_port: int = 14540
    local_port_base: int = 24540
    gcs_port: int = 14550
    control_port: int = 0  # 0: pick a free one
    mesh_listen: str = "tcp/127.0.0.1:7447"
    rate_hz: float | None = None
    stop_at_target: bool = True
    sitl_params: tuple[str, ...] = ()
    change_density: Path | None = None
    change_at_s: float = 0.0
    sample_period_s: float = 0.2
    start_timeout_s: float = 60.0
    mavlink_loss_pct: float = 0.0  # every vehicle's MAVLink links drop this share of datagrams, each way
    mesh_loss_pct: float = 0.0  # every companion drops this share of its outgoing states and status (test-only)
    mesh_latency_ms: float = 0.0  # ... and delivers the rest this late (simulated ms)
    #: each drone's launch ground above the origin's (m; one number or one per drone, "0,4,-3"; None: all 0)
    ground_m: str | None = None
    #: the vehicles' GPS altitude bias (m; as ground_m, or "random": ±3 m per vehicle; None: none)
    amsl_bias_m: str | None = None
    #: where the companions take home AMSL from: "vehicle" (HOME_POSITION) or "surveyed" (each launch point's
    #: true ground AMSL written into vehicle.home_amsl_m, as a surveyed site would give it)
    home_amsl: str = "vehicle"


@dataclass
class DroneLive:
    """What the sim knows of one drone right now (for progress and the summary)."""

    id: int
    mode: str = "starting"  # the companion's status mode; "refused" when its start-up check refused to fly
    link: dict[str, float] = field(default_factory=dict)
    in_control: bool = False
    reason: str | None = None  # why it was refused: every refused parameter as NAME = VALUE


@dataclass
class SwarmResult:
    """The monitor's samples plus per-drone measurements and the run's facts."""

    monitor: Monitor
    drones: dict[int, DroneLive]
    run_dir: Path
    reached_target: bool
    sim_time_s: float
    wall_time_s: float
    mesh_endpoint: str
    changed_density_at_s: float | None = None
    errors: list[str] = field(default_factory=list)


def _raw_density(scenario_path: Path) -> dict[str, Any]:
    """The scenario's [density] table as the mesh's JSON-like dict (a density file is inlined)."""
    data = tomllib.loads(scenario_path.read_text(encoding="utf-8"))
    table = dict(data["density"])
    if "file" in table:
        path = scenario_path.parent / str(table["file"])
        if path.suffix not in (".json", ".geojson"):
            raise ValueError(f"{scenario_path}: density.file {path.name}: only JSON maps can go over the mesh")
        return dict(json.loads(path.read_text(encoding="utf-8")))
    return table


class SwarmRefused(ProcessError):
    """Every companion's start-up check refused its vehicle: no drone could fly. ``drones`` says why."""

    def __init__(self, drones: dict[int, DroneLive]) -> None:
        self.drones = drones
        super().__init__("no drone could fly: " + "; ".join(f"drone {i} refused ({d.reason})"
                                                            for i, d in sorted(drones.items())))


class Swarm:
    """One run of the full simulation. ``run()`` blocks; ``request_stop()`` may be called from any thread.

    A drone whose companion refuses its vehicle at start-up (exit status 3: the failsafe check) is marked
    ``refused`` with the reason and left on the ground; the others fly, and only they are monitored. If every
    drone is refused, ``run()`` raises ``SwarmRefused``."""

    def __init__(self, options: SwarmOptions, progress: Callable[[float, float, dict[int, DroneLive], Monitor], None]
                 | None = None) -> None:
        self.o = options
        self.progress = progress
        self.scenario = Scenario.load(options.scenario)
        self.scenario_path = resolve_scenario_path(options.scenario)
        #: each drone's vehicle-model instance (its rank in the scenario; also its ports' offset)
        self.ranks = {d.id: k for k, d in enumerate(self.scenario.drones)}
        self.sitl_params = [self._instance_param(p) for p in options.sitl_params]
        n = len(self.scenario.drones)
        self.grounds = per_drone_values("--ground-m", options.ground_m, n) or [0.0] * n
        per_drone_values("--amsl-bias-m", options.amsl_bias_m, n, allow_random=True)  # checked here, used by sitl
        if options.home_amsl not in ("vehicle", "surveyed"):
            raise InputError("--home-amsl", options.home_amsl, "expected vehicle or surveyed")
        self.children: list[Child] = []
        self.stop_event = threading.Event()
        self.drones = {d.id: DroneLive(d.id) for d in self.scenario.drones}
        self._lock = threading.Lock()
        self.op: Any = None  # the operator client, once started
        self.control_port = 0  # the vehicle model's control interface, once started
        self._status_sub: Any = None

    def request_stop(self) -> None:
        self.stop_event.set()

    # ------------------------------------------------------------------ start-up
    def _env(self, zenoh_runtime: str | None = None) -> dict[str, str]:
        from mesh.config import SINGLE_WORKER_RUNTIME

        return {"ZENOH_RUNTIME": zenoh_runtime or SINGLE_WORKER_RUNTIME, "OPENBLAS_NUM_THREADS": "1",
                "PYTHONUNBUFFERED": "1"}

    def _start_sitl(self) -> tuple[int, Child]:
        """Spawn the vehicle model (not waited for: the router starts meanwhile); its control port."""

        from companion.sim.procs import free_udp_block

        o, sc = self.o, self.scenario
        n = len(sc.drones)
        # never inside the vehicles' own ports: nothing is bound there yet, so a probe would find them free
        taken = {*range(o.base_port, o.base_port + n), *range(o.local_port_base, o.local_port_base + n), o.gcs_port}
        control = o.control_port or free_udp_block(1, avoid=taken)
        origin = sc.origin or DEFAULT_ORIGIN
        spawn = ";".join(f"{d.initial.x:g},{d.initial.y:g}" for d in sc.drones)
        argv = python_argv("-m", "sitl_mock", "--instances", str(len(sc.drones)), "--autopilot", o.autopilot,
                           "--home", ",".join(f"{v:.9g}" for v in origin), "--spawn", spawn,
                           "--speed", f"{o.speed:g}", "--base-port", str(o.base_port),
                           "--local-port-base", str(o.local_port_base), "--gcs-port", str(o.gcs_port),
                           "--control-port", str(control))
        # a swarm flown by its companions, without transmitters: ArduPilot's throttle failsafe off, as
        # docs/vehicle.md says to set it (or it refuses to arm: "RC not found"); --sitl-param may override
        for p in (*NO_TRANSMITTER_PARAMS.get(o.autopilot, ()), *self.sitl_params):
            argv += ["--param", p]
        if o.mavlink_loss_pct > 0:
            argv += ["--loss", f"{o.mavlink_loss_pct:g}"]
        if any(self.grounds):
            argv += ["--ground-m", ",".join(f"{g:g}" for g in self.grounds)]
        if o.amsl_bias_m is not None:
            argv += ["--amsl-bias-m", o.amsl_bias_m]
        # last: if this process dies, the vehicle model outlives the companions (they leave it holding)
        child = Child("sitl_mock", argv, o.run_dir / "logs" / "sitl.log", self._env(), stdout_pipe=True, last=True)
        self.children.append(child)
        return control, child

    def _instance_param(self, item: str) -> str:
        """``DRONE:NAME=VALUE`` (the scenario's drone id) -> the vehicle model's ``INSTANCE:NAME=VALUE``."""
        head, sep, rest = item.partition(":")
        if not sep or "=" in head:
            return item
        if not head.strip().isdigit() or int(head) not in self.ranks:
            raise InputError("--sitl-param", item, f"no drone {head.strip()!r} in the scenario "
                             f"(drones: {' '.join(str(i) for i in self.ranks)})")
        return f"{self.ranks[int(head)]}:{rest}"

    def _start_router(self) -> Child:
        """Spawn the Zenoh router (not waited for)."""
        argv = python_argv("-m", "mesh.router", "--listen", self.o.mesh_listen, "--lease-ms", "2000")
        if large_swarm(self.scenario):
            argv += ["--swarm", SWARM, "--batch-states-hz", f"{LARGE_SWARM_BATCH_HZ * self.o.speed:g}"]
        from mesh.config import ROUTER_RUNTIME

        child = Child("mesh.router", argv, self.o.run_dir / "logs" / "router.log", self._env(ROUTER_RUNTIME),
                      stdout_pipe=True, last=True)
        self.children.append(child)
        return child

    def _start_companions(self, operator_pub: Path) -> None:
        o, sc = self.o, self.scenario
        origin_amsl_m = (sc.origin or DEFAULT_ORIGIN)[2]
        for rank, d in enumerate(sc.drones):
            doc = companion_config(
                sc, d, connection=f"udpin://127.0.0.1:{o.base_port + rank}", mesh_endpoint=o.mesh_listen,
                swarm=SWARM, operator_pub=operator_pub, record_path=o.run_dir / "records" / f"drone-{d.id}.jsonl",
                time_scale=o.speed, rate_hz=o.rate_hz, rank=rank,
                home_amsl_m=origin_amsl_m + self.grounds[rank] if o.home_amsl == "surveyed" else None,
            )
            if o.mesh_loss_pct > 0 or o.mesh_latency_ms > 0:
                doc["sim"].update(mesh_loss_pct=o.mesh_loss_pct, mesh_latency_ms=o.mesh_latency_ms)
            path = write_companion_config(o.run_dir / "config" / f"drone-{d.id}.toml", doc)
            argv = python_argv("-m", "companion.cli", "companion", "--config", str(path))
            self.children.append(Child(f"companion-{d.id}", argv, o.run_dir / "logs" / f"drone-{d.id}.log",
                                       self._env(), nice=COMPANION_NICE))

    # ------------------------------------------------------------------ run
    def start(self) -> None:
        """Start every process, publish the scenario's configuration and command ``start`` (acknowledged by
        every drone). Afterwards ``op`` is the operator client and ``control_port`` the vehicle model's
        control interface. Call ``close()`` in any case (``run()`` does both around the monitor)."""
        from mesh import MeshConfig, OperatorClient, load_private_key
        from mesh.signing import generate_keypair

        o = self.o
        o.run_dir.mkdir(parents=True, exist_ok=True)
        (o.run_dir / "scenario.toml").write_text(self.scenario_path.read_text(encoding="utf-8"), encoding="utf-8")
        keys_dir = o.run_dir / "keys"
        keys_dir.mkdir(exist_ok=True)
        for f in keys_dir.glob("operator.*"):
            f.unlink()
        key_path, pub_path = generate_keypair(keys_dir / "operator")
        self.control_port, sitl = self._start_sitl()
        router = self._start_router()  # the two start side by side (each takes a second or two to import)
        for child in (sitl, router):
            child.wait_ready("READY", 30.0)
        self._start_companions(pub_path)
        cfg = MeshConfig(swarm=SWARM, mode="client", connect=(o.mesh_listen,), lease_ms=2000, time_scale=o.speed)
        op = self.op = OperatorClient(cfg, load_private_key(key_path)).open()
        self._status_sub = op.session.declare_subscriber(f"ptzcov/{SWARM}/drone/*/status", self._on_status)
        self._publish_configuration(op)
        self._wait_alive(op)
        flying = self.flying_ids()
        if not flying:
            raise SwarmRefused(self.drones)
        if len(flying) < len(self.drones):  # the monitor watches the drones that fly
            sc = self.scenario
            self.scenario = replace(sc, drones=tuple(d for d in sc.drones if d.id in flying))
            self.scenario.__dict__.pop("problem", None)
        res = op.command("start", "all", expect=flying, timeout_s=10.0)
        if res.missing:
            raise ProcessError(f"drones {sorted(res.missing)} did not acknowledge start")
        refused = {i: a.detail for i, a in res.acks.items() if not a.accepted}
        if refused:
            raise ProcessError(f"start refused: {refused}")

    def close(self) -> None:
        """Close the operator and stop every child by pid: companions first (they leave their vehicles
        holding), then the mesh, then the vehicle models."""
        if self._status_sub is not None:
            with contextlib.suppress(Exception):
                self._status_sub.undeclare()
            self._status_sub = None
        if self.op is not None:
            self.op.close()
            self.op = None
        stop_all([c for c in self.children if c.name.startswith("companion")])
        stop_all([c for c in self.children if not c.name.startswith("companion")])

    def flying_ids(self) -> set[int]:
        """The drones not refused at start-up."""
        return {i for i, d in self.drones.items() if d.mode != "refused"}

    def run(self) -> SwarmResult:
        from sitl_mock.control import ControlClient

        wall0 = time.monotonic()
        result: SwarmResult | None = None
        try:
            self.start()
            monitor = Monitor(self.scenario)  # after start: without the drones refused there
            result = SwarmResult(monitor, self.drones, self.o.run_dir, False, 0.0, 0.0, self.o.mesh_listen)
            with ControlClient(self.control_port) as cc:
                self._monitor(cc, self.op, monitor, result)
        finally:
            self.close()
            if result is not None:
                result.wall_time_s = time.monotonic() - wall0
        return result

    def _publish_configuration(self, op: Any) -> None:
        sc = self.scenario
        ob = sc.objective
        region = [(float(x), float(y)) for x, y in list(sc.region.exterior.coords)[:-1]]
        op.publish_density(
            region=region, density=_raw_density(self.scenario_path), origin=sc.origin or DEFAULT_ORIGIN,
            baseline=None if ob.gsd_cm is not None else ob.baseline_m2_per_px, gsd_cm=ob.gsd_cm,
            aoi_threshold=ob.aoi_threshold, target_coverage=ob.target_coverage,
        )
        for d in sc.drones:
            v = d.view_angle
            if v is not None:
                op.set_view_angle(d.id, yaw=v.yaw_rad, pan=v.pan_rad, tilt=v.tilt_rad, gain=v.gain_per_s)

    def _wait_alive(self, op: Any) -> None:
        deadline = time.monotonic() + self.o.start_timeout_s
        while time.monotonic() < deadline and not self.stop_event.is_set():
            for c in list(self.children):
                if not c.alive():
                    drone_id = _companion_id(c.name)
                    if drone_id is not None and c.proc.poll() == COMPANION_EXIT_REFUSED:
                        self._mark_refused(drone_id, c)
                        self.children.remove(c)  # exited as it should: not a child that died
                        continue
                    raise ProcessError(f"{c.name} exited with {c.proc.poll()} during start-up: {c.tail()}")
            want = self.flying_ids()
            if not want:
                return
            alive = op.alive_ids(timeout_s=0.3)
            ready = {i for i, d in self.drones.items() if d.mode == "idle"}
            if want <= alive and want <= ready:
                return
            time.sleep(0.2)
        if self.stop_event.is_set():
            raise ProcessError("stopped during start-up (SIGTERM), before every companion was ready")
        raise ProcessError(f"companions not ready within {self.o.start_timeout_s:g} s: "
                           f"{ {i: d.mode for i, d in self.drones.items()} }")

    def _mark_refused(self, drone_id: int, child: Child) -> None:
        """The reason from the companion's flight record (its ``refused`` event), else its log's last line."""
        from companion.record.format import read_records

        reason = None
        record = self.o.run_dir / "records" / f"drone-{drone_id}.jsonl"
        with contextlib.suppress(OSError):
            for rec in read_records(record):
                if rec.get("type") == "event" and rec.get("event") == "refused":
                    reason = str(rec.get("detail"))
        if reason is None:
            lines = child.tail(2000).strip().splitlines()
            reason = lines[-1] if lines else f"exit status {COMPANION_EXIT_REFUSED}"
        with self._lock:
            d = self.drones[drone_id]
            d.mode, d.reason = "refused", reason

    def _on_status(self, sample: Any) -> None:
        from mesh import DroneStatus, decode
        from mesh.keys import parse_key

        try:
            pk = parse_key(str(sample.key_expr))
            m = decode(sample.payload.to_bytes(), expect_kind="status")
        except Exception:
            return
        if pk is None or pk.drone_id not in self.drones or not isinstance(m, DroneStatus) \
                or self.drones[pk.drone_id].mode == "refused":
            return
        if m.drone_id != pk.drone_id:
            return
        with self._lock:
            d = self.drones[pk.drone_id]
            d.mode = str(m.mode)
            d.link = {str(k): float(v) for k, v in m.link.items()}
            d.in_control = bool(d.link.get("in_control", 0.0))

    def _monitor(self, cc: Any, op: Any, monitor: Monitor, result: SwarmResult) -> None:
        o = self.o
        t0 = float(cc.ping()["t"])
        next_sample = 0.0
        target = self.scenario.objective.target_coverage
        changed = o.change_density is None
        covered_once: set[int] = set()
        while not self.stop_event.is_set():
            for c in self.children:
                if not c.alive():
                    raise ProcessError(f"{c.name} died (exit {c.proc.poll()}): {c.tail()}")
            t = float(cc.ping()["t"]) - t0
            if t < next_sample:
                time.sleep(min(0.05, (next_sample - t) / o.speed))
                continue
            next_sample = t + o.sample_period_s
            # all at one simulated instant: one request per drone spans seconds on a loaded machine, and
            # distances between such samples are not separations
            snapshot = cc.truths(MONITOR_TRUTH_FIELDS)
            truths = {d.id: snapshot[self.ranks[d.id]] for d in self.scenario.drones}
            with self._lock:
                flying = [d for d in self.drones.values() if d.mode != "refused"]
                in_control = {d.id: d.mode in ("coverage", "paused") for d in flying}
                covering = all(d.mode == "coverage" for d in flying)
            # once every drone has covered, a brief pause of one (stale inputs on a lossy link) does not
            # make a reached target unreached
            covered_once.update(d.id for d in flying if d.mode == "coverage")
            all_started = len(covered_once) == len(flying)
            area = monitor.sample(t, truths, in_control)
            result.sim_time_s = t
            if self.progress is not None:
                self.progress(t, area, self.drones, monitor)
            if not changed and covering and t >= o.change_at_s:
                assert o.change_density is not None
                self._change_density(op, monitor, o.change_density)
                result.changed_density_at_s = t
                changed = True
                continue
            if (o.stop_at_target and changed and all_started and target is not None and area >= target
                    and (result.changed_density_at_s is None or t > result.changed_density_at_s + 1.0)):
                result.reached_target = True
                break
            if t >= o.duration_s:
                break
        monitor.finish()
        if target is not None and monitor.result.area_coverage and monitor.result.area_coverage[-1] >= target:
            result.reached_target = result.reached_target or not o.stop_at_target
        monitor.result.reached_target = result.reached_target

    def _change_density(self, op: Any, monitor: Monitor, path: Path) -> None:
        """The operator publishes a new map mid-run; the monitor measures the new AOI from now on."""
        sc = self.scenario
        origin = sc.origin or DEFAULT_ORIGIN
        new_map = load_density_file(path, origin)
        table = json.loads(path.read_text(encoding="utf-8"))
        ob = sc.objective
        region = [(float(x), float(y)) for x, y in list(sc.region.exterior.coords)[:-1]]
        op.publish_density(region=region, density=table, origin=origin,
                           baseline=None if ob.gsd_cm is not None else ob.baseline_m2_per_px, gsd_cm=ob.gsd_cm,
                           aoi_threshold=ob.aoi_threshold, target_coverage=ob.target_coverage)
        self.scenario = sc.with_density(new_map)
        monitor.set_scenario(self.scenario)


def _companion_id(child_name: str) -> int | None:
    head, _, tail = child_name.partition("-")
    return int(tail) if head == "companion" and tail.isdigit() else None


def refused_drone(d: DroneLive) -> dict[str, Any]:
    """A refused drone's entry in the summary's ``drones``."""
    return {"id": d.id, "state": "refused", "reason": d.reason}


def refused_summary(scenario: Scenario, drones: dict[int, DroneLive], run_dir: Path, mesh_endpoint: str,
                    wall_time_s: float) -> dict[str, Any]:
    """The summary of a run in which no drone could fly (``SwarmRefused``): the same keys as ``summary``,
    nothing measured, every drone ``refused`` with its reason."""
    return {
        "scenario": scenario.name, "mode": "full", "reached_target": False,
        "target": scenario.objective.target_coverage,
        "final_coverage": {"area": None, "weighted": None}, "coverage_over_time": [],
        "min_separation_m": {"horizontal": None, "3d": None}, "sim_time_s": 0.0, "steps": 0,
        "drones": [refused_drone(d) for _, d in sorted(drones.items())], "violations": [],
        "wall_time_s": round(wall_time_s, 3), "speed": None, "mesh_endpoint": mesh_endpoint,
        "run_dir": str(run_dir),
    }


def default_run_dir(scenario: str) -> Path:
    """``./ptzcov-runs/<scenario>-<time>``."""
    stem = Path(scenario).stem if os.sep in scenario else scenario
    return Path("ptzcov-runs") / f"{stem}-{time.strftime('%Y%m%d-%H%M%S')}"


def summary(result: SwarmResult) -> dict[str, Any]:
    """The summary of a full run (docs/sim.md, "Summary JSON"; ``mode`` = "full"). ``tick_rate_hz`` is each
    companion's achieved
    control rate (simulated Hz, from its status); ``max_setpoint_gap_s`` the larger of the vehicle's own
    time-since-setpoint while in OFFBOARD/GUIDED (sampled) and the companion's measured stream gap."""
    from companion.sim.summary import summary as kinematic_summary

    r = result.monitor.result
    data = kinematic_summary(r)
    data["mode"] = "full"
    data["reached_target"] = result.reached_target
    data["target"] = result.monitor.scenario.objective.target_coverage
    for d in data["drones"]:
        live = result.drones[d["id"]]
        track = result.monitor.tracks[d["id"]]
        d["tick_rate_hz"] = round(live.link.get("tick_rate_hz", 0.0), 3)
        gap = max(track.max_gap_s, live.link.get("setpoint_gap_s", 0.0))
        d["max_setpoint_gap_s"] = round(gap, 4)
        d["state"] = live.mode
    data["drones"] = sorted(data["drones"] + [refused_drone(d) for d in result.drones.values()
                                              if d.mode == "refused"], key=lambda d: int(d["id"]))
    data["sim_time_s"] = round(result.sim_time_s, 3)
    data["wall_time_s"] = round(result.wall_time_s, 3)
    data["speed"] = round(result.sim_time_s / result.wall_time_s, 3) if result.wall_time_s > 0 else None
    data["mesh_endpoint"] = result.mesh_endpoint
    data["run_dir"] = str(result.run_dir)
    if result.changed_density_at_s is not None:
        data["density_changed_at_s"] = round(result.changed_density_at_s, 3)
    for v in data["violations"]:
        if isinstance(v.get("worst"), float) and not math.isfinite(v["worst"]):
            v["worst"] = None
    return data
