"""Benchmark: one companion control tick — compute time, and telemetry-to-setpoint latency.

    python bench/tick/run.py [--ticks 300] [--drones 16] [--loop locked|grid|triggered] [--json]

Compute: ``ControlCore.footprint`` + ``ControlCore.step`` (what ``CompanionApp._tick`` computes) for a
drone in the middle of the swarm bench's grid scenario (avoidance on, every angle free), its grid
neighbours as the mesh would hand them over, the own state moving a little every tick. Median and p99.

Latency: an in-process vehicle model (``sitl_mock.Simulator``, one PX4 vehicle streaming GLOBAL_POSITION_INT
at 10 Hz) and a ``VehicleLink``, driven by the companion's own ``FixedRateLoop`` on the real clock, whose tick
does what ``CompanionApp._tick`` does: drain the socket, ``link.state()``, the compute above, then the
setpoint at once (``send_now``). ``--loop`` picks the loop: ``locked`` (the default: the grid phase-locked to
the position's arrival), ``grid`` (the grid running free) or ``triggered`` (``control.tick_on_telemetry``).
Latency = the time the SET_POSITION_TARGET_LOCAL_NED carrying a tick's command went out − the kernel's
arrival stamp of the datagram with the position that tick read (``companion.vehicle.rx_stamps``): the wait
in the socket, decoding, the compute and the send. The first second (the lock's pull-in) is not counted.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import statistics
import sys
import tempfile
import time
import tomllib
from pathlib import Path
from types import SimpleNamespace
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "swarm"))

from scenario import grid_scenario

from companion.coverage.camera import CameraSpec
from companion.coverage.controller import Neighbour
from companion.coverage.cost import Camera
from companion.coverage.scenario import Scenario
from companion.node.config import load_config
from companion.node.tick import ControlCore, ReadBack, parse_operator_map
from companion.sim.configs import companion_config, write_companion_config

ALL = frozenset({"x", "y", "z", "yaw", "pan", "tilt", "focal"})


def _pct(values: list[float], q: float) -> float:
    v = sorted(values)
    return v[min(len(v) - 1, int(q * len(v)))]


def build_core(n_drones: int, workdir: Path) -> tuple[ControlCore, Scenario, int]:
    """The control core of the grid's most central drone, with the operator map in force."""
    from mesh.signing import generate_keypair

    path = workdir / "grid.toml"
    path.write_text(grid_scenario(n_drones, spacing_m=22.0), encoding="utf-8")  # overlapping, within R
    sc = Scenario.load(str(path))
    rank = min(range(len(sc.drones)), key=lambda k: math.hypot(sc.drones[k].initial.x, sc.drones[k].initial.y))
    _, pub = generate_keypair(workdir / "operator")
    d = sc.drones[rank]
    doc = companion_config(sc, d, connection="udpin://127.0.0.1:14540", mesh_endpoint="tcp/127.0.0.1:7447",
                           swarm="bench", operator_pub=pub, record_path=workdir / "rec.jsonl", time_scale=1.0,
                           rate_hz=None, rank=rank)
    cfg = load_config(write_companion_config(workdir / "drone.toml", doc))
    core = ControlCore(cfg, sc.camera if hasattr(sc, "camera") else CameraSpec(), ALL, cfg.limits)
    table = tomllib.loads(path.read_text(encoding="utf-8"))
    region = tuple(tuple(p) for p in table["region"]["polygon"])
    msg = SimpleNamespace(version=(1, 1), density=table["density"], region=region, baseline=1000.0, gsd_cm=None,
                          aoi_threshold=math.exp(-1), target_coverage=0.99)
    core.set_map(parse_operator_map(msg, cfg.geofence, cfg.origin))
    return core, sc, rank


def neighbours_of(core: ControlCore, sc: Scenario, rank: int) -> list[Neighbour]:
    ctrl = core.controller
    assert ctrl is not None
    out = []
    for k, d in enumerate(sc.drones):
        if k == rank:
            continue
        st = d.initial
        fp = ctrl.problem.footprint(Camera(core.camera, st))
        out.append(Neighbour(id=d.id, state=st, camera=core.camera, footprint=fp, age_s=0.05, max_speed_m_s=5.0))
    return out


def readback(sc: Scenario, rank: int, k: int) -> ReadBack:
    s = sc.drones[rank].initial
    a = 0.05 * k
    return ReadBack(s.x + 2 * math.cos(a), s.y + 2 * math.sin(a), s.z, 0.1, 0.1, 0.0, s.yaw_rad + 0.01 * k % 0.3,
                    0.1 + 0.05 * math.sin(a), -0.05, s.focal_mm)


def compute_bench(core: ControlCore, sc: Scenario, rank: int, ticks: int) -> dict[str, Any]:
    nbrs = neighbours_of(core, sc, rank)
    times, cpu, used = [], [], []
    for k in range(ticks):
        rb = readback(sc, rank, k)
        t0, c0 = time.perf_counter(), time.thread_time()
        core.footprint(rb.camera_state())
        out = core.step(rb, nbrs, 0.1)
        times.append(time.perf_counter() - t0)
        cpu.append(time.thread_time() - c0)  # this thread's CPU: what a shared, loaded machine cannot inflate
        used.append(len(out.command.diagnostics.coverage_neighbours))
    return {"ticks": ticks, "neighbours_given": len(nbrs), "coverage_neighbours_median": statistics.median(used),
            "compute_ms_median": round(1e3 * statistics.median(times), 3),
            "compute_ms_p99": round(1e3 * _pct(times, 0.99), 3), "compute_ms_max": round(1e3 * max(times), 3),
            "compute_cpu_ms_median": round(1e3 * statistics.median(cpu), 3),
            "compute_cpu_ms_p99": round(1e3 * _pct(cpu, 0.99), 3)}


LOOPS = {
    "locked": "fixed 10 Hz grid phase-locked to the position's arrival (the default: control.lock_to_telemetry)",
    "grid": "fixed 10 Hz grid running free (control.lock_to_telemetry = false)",
    "triggered": "ticks when the position arrives (control.tick_on_telemetry)",
}


def latency_bench(core: ControlCore, sc: Scenario, rank: int, ticks: int, loop: str = "locked") -> dict[str, Any]:
    """Telemetry-to-setpoint latency through the companion's own loop (``FixedRateLoop``, real clock) in
    one of ``LOOPS``, against an in-process vehicle model streaming GLOBAL_POSITION_INT at 10 Hz."""
    import asyncio
    import socket

    from companion.node.clock import ScaledClock
    from companion.node.loop import FixedRateLoop
    from companion.vehicle import GeodeticOrigin, LinkConfig, VehicleLink
    from sitl_mock import SimConfig, Simulator, VehicleConfig

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = int(s.getsockname()[1])
    sim = Simulator([VehicleConfig(instance=0, autopilot="px4", target_port=port, local_port=0)],
                    SimConfig(speed=1.0, control_port=0))
    nbrs = neighbours_of(core, sc, rank)
    lat: list[float] = []
    with sim:
        link = VehicleLink(LinkConfig(f"udpin://127.0.0.1:{port}",
                                      origin=GeodeticOrigin(47.397742, 8.545594, 488.0))).open(timeout_s=10.0)
        link.set_tick_period(0.1)  # as the companion: the receiver reads just before each 10 Hz tick
        try:
            if not link.receive_stamps:
                raise SystemExit("this machine gives no kernel receive stamps: latency not measurable here")
            streamer = link.streamer
            raw_send = streamer._send
            sent_at: list[float] = []

            def send(fields: Any) -> None:
                raw_send(fields)
                sent_at.append(time.monotonic())

            streamer._send = send
            streamer.start()
            runner = FixedRateLoop(ScaledClock(), 10.0)
            used: list[float | None] = [None]
            trigger = None

            def tick(now: float, dt: float) -> None:  # what CompanionApp._tick does, in the same order
                link.settle()
                st = link.state()
                used[0] = st.position_rx_s
                k = runner.stats.ticks
                rb = readback(sc, rank, k)
                core.footprint(rb.camera_state())
                core.step(rb, nbrs, 0.1)
                n = len(sent_at)
                streamer.set_velocity(0.0, 0.0, 0.0, 0.0, validity_s=0.5)  # link.set_velocity(send_now=True)
                streamer.send_now()
                if st.position_rx_s is not None and len(sent_at) > n and k >= 10:  # 1 s to lock
                    lat.append(sent_at[n] - st.position_rx_s)

            async def main() -> None:
                nonlocal trigger
                stop = asyncio.Event()
                trigger = asyncio.Event() if loop == "triggered" else None
                aloop = asyncio.get_running_loop()

                def arm(on: bool) -> None:  # as CompanionApp._watch_telemetry
                    link.watch_positions(position if on else None)

                def position() -> None:
                    if trigger is not None:
                        aloop.call_soon_threadsafe(trigger.set)

                def arrival() -> float | None:
                    return used[0]  # ScaledClock(1) is time.monotonic(): no conversion

                await runner.run(tick, stop, max_ticks=ticks + 10, trigger=trigger, arm=arm,
                                 phase=arrival if loop == "locked" else None)

            asyncio.run(main())
            time.sleep(0.2)
        finally:
            link.close()
    return {"loop": LOOPS[loop], "latency_ms_median": round(1e3 * statistics.median(lat), 2),
            "latency_ms_p99": round(1e3 * _pct(lat, 0.99), 2), "latency_ms_max": round(1e3 * max(lat), 2),
            "latency_samples": len(lat), "dropped_frames": link.dropped}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=int, default=300)
    parser.add_argument("--drones", type=int, default=16)
    parser.add_argument("--no-latency", action="store_true")
    parser.add_argument("--loop", choices=sorted(LOOPS), default="locked",
                        help="the control loop measured: " + "; ".join(f"{k}: {v}" for k, v in LOOPS.items()))
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        core, sc, rank = build_core(args.drones, Path(tmp))
        result: dict[str, Any] = {"machine": f"{platform.machine()}, {os.cpu_count()} cores, Python "
                                             f"{platform.python_version()}", "drones": args.drones}
        result.update(compute_bench(core, sc, rank, args.ticks))
        if not args.no_latency:
            result.update(latency_bench(core, sc, rank, args.ticks, args.loop))
    print(json.dumps(result))


if __name__ == "__main__":
    main()
