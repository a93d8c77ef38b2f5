"""Fixtures for the fault tests: a real swarm (vehicle models, Zenoh router, one companion process per drone,
the operator) on free loopback ports, and the honest sources of what happened — the vehicle model's ground
truth (sampled all along by a ``Tracer`` thread) and the companions' flight records.

Two ways to run the swarm:

* ``SimProcess``: ``ptzcov sim`` itself as a subprocess (``--no-stop``), driven from outside with the
  operator CLI (``ptzcov status/hold/start/land/rtl``, subprocesses) and the vehicle model's control port;
* ``FaultSwarm``: ``companion.sim.swarm.Swarm`` started in the test process (``start()``/``close()``), for
  faults the sim would treat as failures (a companion killed with SIGKILL, then restarted).

Every process is stopped by pid in the fixtures' ``finally``; every wait is bounded.
"""

from __future__ import annotations

import functools
import json
import math
import os
import signal
import subprocess
import sys
import threading
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from companion.record.format import read_records
from companion.sim.procs import Child
from tests.e2e.conftest import SPEED, free_tcp_port, free_udp_block
from tests.harness import ChildProcess, wait_until

SCENARIO = Path(__file__).with_name("faults-3.toml")
#: vehicle parameters of every fault run: the offboard-loss action the companion's start-up check asks for
#: (Hold), and faster take-off, landing (PX4 caps MPC_LAND_SPEED at MPC_Z_VEL_MAX_DN) and a low RTL altitude
#: to keep CI short
SITL_PARAMS = ("COM_OBL_RC_ACT=5", "MPC_TKO_SPEED=5", "MPC_Z_VEL_MAX_UP=5", "MPC_LAND_SPEED=3", "MPC_Z_VEL_MAX_DN=3",
               "RTL_RETURN_ALT=30")
#: avoidance radius of faults-3.toml (m, horizontal)
R_AVOID = 20.0
TRUTH_KEYS = ("t", "x", "y", "z", "vx", "vy", "vz", "yaw_rad", "gimbal_q_vehicle", "focal_mm", "mode", "behaviour",
              "armed", "landed", "setpoint_age_s", "last_setpoint_t", "mode_since", "failsafe",
              "gimbal_joints_deg", "guided_timeout_stop_t", "faults")


class Tracer:
    """Samples every vehicle's truth about every 0.1 wall s on its own control client (its own thread)."""

    def __init__(self, control_port: int, n: int) -> None:
        from sitl_mock.control import ControlClient

        self.n = n
        self.rows: list[list[dict[str, Any]]] = []  # per sample: one subset truth per vehicle
        self._cc = ControlClient(control_port)
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._run, name="tracer", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(0.1):
            try:
                row = [{k: tr.get(k) for k in TRUTH_KEYS} for tr in self._cc.truths(TRUTH_KEYS)[:self.n]]
            except Exception:  # the vehicle model is going away
                continue
            with self._lock:
                self.rows.append(row)

    def since(self, t0: float) -> list[list[dict[str, Any]]]:
        """Samples from sim time ``t0`` on."""
        with self._lock:
            return [r for r in self.rows if r[0]["t"] >= t0]

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=3.0)
        self._cc.close()


def horizontal(a: dict[str, Any], b: dict[str, Any]) -> float:
    return math.hypot(a["x"] - b["x"], a["y"] - b["y"])


def min_pair_distance(rows: list[list[dict[str, Any]]], airborne_only: bool = True) -> float:
    """The smallest horizontal distance between any two vehicles over the samples (both airborne)."""
    best = math.inf
    for row in rows:
        for i in range(len(row)):
            for j in range(i + 1, len(row)):
                if airborne_only and (row[i]["landed"] or row[j]["landed"]):
                    continue
                best = min(best, horizontal(row[i], row[j]))
    return best


def coverage_by(row: list[dict[str, Any]], drones: tuple[int, ...]) -> float:
    """Area coverage of faults-3's area of interest by the true footprints of ``drones`` (ids) only."""
    from companion.coverage.cost import Camera
    from companion.coverage.coverage_rate import area_coverage
    from companion.sim.monitor import truth_state

    sc = _scenario()
    specs = {d.id: d.camera for d in sc.drones}
    fps = [sc.problem.footprint(Camera(specs[i], truth_state(row[i - 1]))) for i in drones]
    return float(area_coverage(sc.area_of_interest, fps))


@functools.cache
def _scenario() -> Any:
    from companion.coverage.scenario import Scenario

    return Scenario.load(str(SCENARIO))


def records(run_dir: Path, drone: int) -> list[dict[str, Any]]:
    """A companion's flight record (every line it flushed, across restarts: the file is appended)."""
    return list(read_records(run_dir / "records" / f"drone-{drone}.jsonl"))


def events(run_dir: Path, drone: int, name: str | None = None) -> list[dict[str, Any]]:
    return [r for r in records(run_dir, drone) if r["type"] == "event" and (name is None or r["event"] == name)]


def ticks_on_wall_clock(run_dir: Path, drone: int) -> list[tuple[float, dict[str, Any]]]:
    """The first boot's ticks with their time on the wall clock (Unix s): ``t`` counts simulated seconds
    from the companion's start, and the header's ``started_unix_s`` was taken just before its first event."""
    recs = records(run_dir, drone)
    header = next(r for r in recs if r["type"] == "header")
    ready = next(r for r in recs if r["type"] == "event")
    end = next((k for k, r in enumerate(recs) if r["type"] == "header" and r is not header), len(recs))
    t0 = float(header["started_unix_s"]) - ready["t"] / SPEED
    return [(t0 + r["t"] / SPEED, r) for r in recs[:end] if r["type"] == "tick"]


def ticks(run_dir: Path, drone: int) -> list[dict[str, Any]]:
    return [r for r in records(run_dir, drone) if r["type"] == "tick"]


# ---------------------------------------------------------------------------------------- ptzcov sim
@dataclass
class SimProcess:
    """A running ``ptzcov sim`` and how to reach it."""

    child: ChildProcess
    run_dir: Path
    endpoint: str
    control_port: int
    state_file: Path
    tracer: Tracer | None = None
    cc: Any = None

    def ptzcov(self, *args: str, timeout_s: float = 40.0) -> subprocess.CompletedProcess[str]:
        """An operator command as a real subprocess against this swarm."""
        argv = [sys.executable, "-m", "companion.cli", *args, "--mesh", self.endpoint, "--swarm", "sim"]
        if args[0] != "status":
            argv += ["--operator-key", str(self.run_dir / "keys" / "operator.key"),
                     "--state-file", str(self.state_file)]
        return subprocess.run(argv, capture_output=True, text=True, timeout=timeout_s,
                              env={**os.environ, "COLUMNS": "160"})

    def status(self) -> dict[int, dict[str, Any]]:
        """``ptzcov status --json``: drone id -> its row."""
        res = self.ptzcov("status", "--json")
        if res.returncode != 0:
            return {}
        return {int(d["id"]): d for d in json.loads(res.stdout)["drones"]}

    def sim_time(self) -> float:
        return float(self.cc.ping()["t"])

    def rows_since(self, t0: float) -> list[list[dict[str, Any]]]:
        assert self.tracer is not None
        return self.tracer.since(t0)


@pytest.fixture(scope="module")
def sim_process(tmp_path_factory: pytest.TempPathFactory) -> Iterator[SimProcess]:
    """``ptzcov sim faults-3.toml --no-stop`` (3 PX4 drones), covering when yielded."""
    from sitl_mock.control import ControlClient

    tmp = tmp_path_factory.mktemp("sim")
    base, local, control = free_udp_block(3), free_udp_block(3), free_udp_block(1)
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    argv = [sys.executable, "-m", "companion.cli", "sim", str(SCENARIO), "--no-stop", "--duration", "900",
            "--speed", f"{SPEED:g}", "--base-port", str(base), "--local-port-base", str(local), "--gcs-port", "0",
            "--control-port", str(control), "--mesh-listen", endpoint, "--run-dir", str(tmp / "run")]
    for p in SITL_PARAMS:
        argv += ["--sitl-param", p]
    child = ChildProcess(argv, "ptzcov-sim", tmp / "sim.log", env={"COLUMNS": "160"})
    sim = SimProcess(child, tmp / "run", endpoint, control, tmp / "operator-epoch.json")
    try:
        def covering() -> bool:
            assert child.alive(), child.tail()
            rows = sim.status()
            return len(rows) == 3 and all(r.get("mode") == "coverage" for r in rows.values())

        wait_until(covering, 90.0, 1.0, message="every drone covering")
        sim.cc = ControlClient(control)
        sim.tracer = Tracer(control, 3)
        yield sim
    finally:
        if sim.tracer is not None:
            sim.tracer.close()
        if sim.cc is not None:
            sim.cc.close()
        child.stop(grace_s=30.0)  # the sim stops every child it started, by pid


# ---------------------------------------------------------------------------------------- in-process swarm
@dataclass
class FaultSwarm:
    """``Swarm`` started in the test process, with a tracer, a control client and companion restarts."""

    swarm: Any
    cc: Any
    tracer: Tracer
    restarts: int = 0

    @property
    def run_dir(self) -> Path:
        return Path(self.swarm.o.run_dir)

    def sim_time(self) -> float:
        return float(self.cc.ping()["t"])

    def truth(self, drone: int) -> dict[str, Any]:
        return dict(self.cc.truth(drone - 1))

    def mode(self, drone: int) -> str:
        return str(self.swarm.drones[drone].mode)

    def companion(self, drone: int) -> Child:
        return [c for c in self.swarm.children if c.name == f"companion-{drone}"][-1]

    def kill(self, drone: int) -> None:
        """SIGKILL the drone's companion (by pid): no shutdown, no hold, nothing flushed after."""
        c = self.companion(drone)
        os.kill(c.pid, signal.SIGKILL)
        c.proc.wait(timeout=10)

    def restart(self, drone: int) -> Child:
        """Start the drone's companion again with the same configuration (a new log file)."""
        old = self.companion(drone)
        self.restarts += 1
        log = old.log_path.with_name(f"{old.log_path.stem}-restart{self.restarts}.log")
        child = Child(old.name, old.argv, log, self.swarm._env())
        self.swarm.children.append(child)  # Swarm.close() stops it with the other companions
        return child

    def wait_modes(self, want: dict[int, str], timeout_s: float) -> None:
        wait_until(lambda: all(self.mode(i) == m for i, m in want.items()), timeout_s, 0.2,
                   message=lambda: f"modes {want} (have { {i: d.mode for i, d in self.swarm.drones.items()} })")


def start_fault_swarm(run_dir: Path, autopilot: str = "px4", sitl_params: tuple[str, ...] = SITL_PARAMS,
                      after_start: Callable[[Any], None] | None = None) -> FaultSwarm:
    """Start ``Swarm`` on faults-3.toml and wait until every drone covers. ``after_start(cc)`` runs as soon
    as every drone acknowledged ``start``, while they are still taking off (a fault in place before they
    cover)."""
    from companion.sim.swarm import Swarm, SwarmOptions
    from sitl_mock.control import ControlClient

    o = SwarmOptions(scenario=str(SCENARIO), run_dir=run_dir, autopilot=autopilot, speed=SPEED,
                     base_port=free_udp_block(3), local_port_base=free_udp_block(3), gcs_port=0,
                     mesh_listen=f"tcp/127.0.0.1:{free_tcp_port()}", sitl_params=sitl_params)
    swarm = Swarm(o)
    cc = tracer = None
    try:
        swarm.start()
        cc = ControlClient(swarm.control_port)
        if after_start is not None:
            after_start(cc)
        tracer = Tracer(swarm.control_port, 3)
        fs = FaultSwarm(swarm, cc, tracer)
        fs.wait_modes({1: "coverage", 2: "coverage", 3: "coverage"}, 90.0)
        return fs
    except BaseException:
        if tracer is not None:
            tracer.close()
        if cc is not None:
            cc.close()
        swarm.close()
        raise


def stop_fault_swarm(fs: FaultSwarm) -> None:
    fs.tracer.close()
    fs.cc.close()
    fs.swarm.close()
