"""Benchmark: one companion control tick — compute time, and telemetry-to-setpoint latency.

    python bench/tick/run.py [--ticks 300] [--drones 16] [--json]

Compute: ``ControlCore.footprint`` + ``ControlCore.step`` (what ``CompanionApp._tick`` computes) for a
drone in the middle of the swarm bench's grid scenario (avoidance on, every angle free), its grid
neighbours as the mesh would hand them over, the own state moving a little every tick. Median and p99.

Latency: an in-process vehicle model (``sitl_mock.Simulator``, one PX4 vehicle) and a ``VehicleLink``; a
loop does what the companion's control loop does with ``control.tick_on_telemetry`` (``companion.node.loop``,
triggered mode): from 3/4 of a
period after the previous tick it waits for the socket to become readable, drains it, and ticks as soon
as a new GLOBAL_POSITION_INT has been decoded — ``link.state()``, the compute above, then
``link.set_velocity(..., send_now=True)``. Latency = the time the SET_POSITION_TARGET_LOCAL_NED carrying
that tick's command went out − the time the socket became readable with the position in it (so it
includes decoding, the compute and the send; not the kernel's own µs). ``--grid`` measures the default loop
instead (ticks on a fixed 10 Hz grid, the socket drained by the tick, the setpoint sent by the tick): the
position then also waits in the socket for up to a period, which this figure does not include.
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


def latency_bench(core: ControlCore, sc: Scenario, rank: int, ticks: int, grid: bool = False) -> dict[str, Any]:
    import select
    import socket

    from companion.vehicle import GeodeticOrigin, LinkConfig, VehicleLink
    from sitl_mock import SimConfig, Simulator, VehicleConfig

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = int(s.getsockname()[1])
    sim = Simulator([VehicleConfig(instance=0, autopilot="px4", target_port=port, local_port=0)],
                    SimConfig(speed=1.0, control_port=0))
    nbrs = neighbours_of(core, sc, rank)
    lat, ages = [], []
    with sim:
        link = VehicleLink(LinkConfig(f"udpin://127.0.0.1:{port}", origin=GeodeticOrigin(47.397742, 8.545594, 488.0),
                                      poll_interval_s=0.15)).open(timeout_s=10.0)  # as the companion
        try:
            streamer = link.streamer
            raw_send = streamer._send
            sent_at: list[float] = []

            def send(fields: Any) -> None:
                raw_send(fields)
                sent_at.append(time.monotonic())

            streamer._send = send
            streamer.start()
            fd = link.fileno()
            assert fd is not None
            period = 0.1
            prev = time.monotonic()
            seen = link.position_updates
            for k in range(ticks):
                arrived: float | None = None
                if grid:
                    prev += period
                    time.sleep(max(0.0, prev - time.monotonic()))
                    link.drain()
                else:
                    time.sleep(max(0.0, prev + 0.75 * period - time.monotonic()))
                    deadline = prev + 1.5 * period
                    while link.position_updates == seen and time.monotonic() < deadline:
                        r, _, _ = select.select([fd], [], [], max(0.0, deadline - time.monotonic()))
                        t_ready = time.monotonic()
                        if r and link.drain() and link.position_updates != seen:
                            arrived = t_ready
                    prev = time.monotonic()
                seen = link.position_updates
                st = link.state()
                if st.position_time_s is None:
                    continue
                ages.append(time.monotonic() - st.position_time_s)
                rb = readback(sc, rank, k)
                core.footprint(rb.camera_state())
                core.step(rb, nbrs, 0.1)
                n = len(sent_at)
                # what link.set_velocity(..., send_now=True) does in control (here without a mode switch)
                streamer.set_velocity(0.0, 0.0, 0.0, 0.0, validity_s=0.5)
                streamer.send_now()
                if arrived is not None and len(sent_at) > n:
                    lat.append(sent_at[n] - arrived)
                elif grid and len(sent_at) > n:
                    lat.append(sent_at[n] - st.position_time_s)  # from decode: the socket wait is on top
            time.sleep(0.2)
        finally:
            link.close()
    return {"latency_ms_median": round(1e3 * statistics.median(lat), 2),
            "latency_ms_p99": round(1e3 * _pct(lat, 0.99), 2), "latency_samples": len(lat),
            "telemetry_age_at_tick_ms_median": round(1e3 * statistics.median(ages), 2),
            "dropped_frames": link.dropped}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=int, default=300)
    parser.add_argument("--drones", type=int, default=16)
    parser.add_argument("--no-latency", action="store_true")
    parser.add_argument("--grid", action="store_true", help="latency of the fixed-grid loop (the old design)")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        core, sc, rank = build_core(args.drones, Path(tmp))
        result: dict[str, Any] = {"machine": f"{platform.machine()}, {os.cpu_count()} cores, Python "
                                             f"{platform.python_version()}", "drones": args.drones}
        result.update(compute_bench(core, sc, rank, args.ticks))
        if not args.no_latency:
            result.update(latency_bench(core, sc, rank, args.ticks, grid=args.grid))
            result["loop"] = "grid (socket drained by the tick)" if args.grid else "triggered by telemetry"
    print(json.dumps(result))


if __name__ == "__main__":
    main()
