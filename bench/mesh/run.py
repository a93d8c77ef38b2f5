"""Mesh benchmark: router + N client drones at 10 Hz on loopback (the `ptzcov sim` topology).

    python bench/mesh/run.py [--sizes 4,16,32] [--repeats 3] [--window 10] [--single-thread-runtime]

For each size: latency median and p99 (HLC age of each state on arrival), delivery ratio
(states received in the window / states published in the window × (N−1)), CPU per drone process
and of the router (% of one core over the window). Prints the medians over the repeats as a
Markdown table plus the machine. Windows are short (10 s) because the 2-core machine is shared.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import select
import signal
import socket
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]
HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(ROOT))

from mesh.config import ROUTER_RUNTIME, SINGLE_WORKER_RUNTIME, MeshConfig  # noqa: E402


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def proc_cpu_s(pid: int) -> float:
    f = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(f[11]) + int(f[12])) / os.sysconf("SC_CLK_TCK")


def read_line(p: subprocess.Popen[bytes], timeout_s: float) -> str:
    assert p.stdout is not None
    r, _, _ = select.select([p.stdout], [], [], timeout_s)
    if not r:
        raise TimeoutError(f"pid {p.pid} silent for {timeout_s} s")
    return p.stdout.readline().decode()


def one_run(n: int, window_s: float, env: dict[str, str]) -> dict[str, float]:
    ep = f"tcp/127.0.0.1:{free_port()}"
    procs: list[subprocess.Popen[bytes]] = []
    try:
        # Children exit when our pipes close, so nothing outlives a killed benchmark.
        router_env = dict(env, ZENOH_RUNTIME=ROUTER_RUNTIME) if "ZENOH_RUNTIME" in env else env
        router = subprocess.Popen([sys.executable, "-m", "mesh.router", "--listen", ep, "--exit-on-stdin-eof"],
                                  cwd=ROOT, env=router_env, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                  stderr=subprocess.DEVNULL)
        procs.append(router)
        assert read_line(router, 20).startswith("READY")
        cfg = MeshConfig(swarm="bench", mode="client", connect=(ep,))
        drones = [subprocess.Popen([sys.executable, str(HERE / "drone.py"), "--id", str(i + 1),
                                    "--config", json.dumps(cfg.to_dict()), "--window", str(window_s)],
                                   cwd=ROOT, env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                   stderr=subprocess.DEVNULL)
                  for i in range(n)]
        procs += drones
        for d in drones:
            json.loads(read_line(d, 120))
        start = time.time() + 2.0  # every drone is up; give subscriptions time to propagate
        for d in drones:
            assert d.stdin is not None
            d.stdin.write(f"{start}\n".encode())
            d.stdin.flush()
        time.sleep(max(0.0, start - time.time()))
        r0 = proc_cpu_s(router.pid)
        time.sleep(window_s)
        r1 = proc_cpu_s(router.pid)
        outs = [json.loads(read_line(d, 60)) for d in drones]
        for d in drones:
            d.wait(10)
    finally:
        for p in reversed(procs):
            if p.poll() is None:
                p.terminate()
                try:
                    p.wait(10)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait(5)
    lat = sorted(v for o in outs for v in o["lat_ms"])
    published = {o["id"]: o["published"] for o in outs}
    expected = sum(published.values()) * (n - 1)
    received = sum(c for o in outs for c in o["received"].values())
    cpu = [o["cpu_s"] / window_s * 100 for o in outs]
    return {
        "lat_med_ms": statistics.median(lat) if lat else float("nan"),
        "lat_p99_ms": lat[min(len(lat) - 1, int(0.99 * len(lat)))] if lat else float("nan"),
        "delivery": received / expected if expected else float("nan"),
        "cpu_drone_pct": statistics.median(cpu),
        "cpu_router_pct": (r1 - r0) / window_s * 100,
        "cpu_total_pct": sum(cpu) + (r1 - r0) / window_s * 100,
        "bytes": float(outs[0]["bytes"]),
        "drops": float(sum(sum(o["drops"].values()) for o in outs)),
        "load1": os.getloadavg()[0],
    }


def machine() -> str:
    model = "?"
    with open("/proc/cpuinfo") as f:
        for line in f:
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    import importlib.metadata as md
    return (f"{model}, {os.cpu_count()} cores, {platform.system()} {platform.release()}, Python "
            f"{platform.python_version()}, eclipse-zenoh {md.version('eclipse-zenoh')}")


def main() -> int:
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))  # run the finally blocks: stop the children
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sizes", default="4,16,32")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--window", type=float, default=10.0, help="measurement window per run, s")
    ap.add_argument("--single-thread-runtime", action="store_true",
                    help="ZENOH_RUNTIME with 1 worker (the router: ROUTER_RUNTIME)")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    env = dict(os.environ, PYTHONPATH=str(ROOT), OPENBLAS_NUM_THREADS="1", PYTHONUNBUFFERED="1")
    if a.single_thread_runtime:
        env["ZENOH_RUNTIME"] = SINGLE_WORKER_RUNTIME
    load0 = os.getloadavg()[0]
    print(f"machine: {machine()}; load average before: {load0:.2f}", file=sys.stderr)
    rows: list[dict[str, Any]] = []
    for n in (int(s) for s in a.sizes.split(",")):
        runs = []
        for r in range(a.repeats):
            res = one_run(n, a.window, env)
            line = ", ".join(f"{k}={v:.3g}" for k, v in res.items())
            print(f"  N={n} run {r + 1}: {line}", file=sys.stderr)
            runs.append(res)
        med = {k: statistics.median(x[k] for x in runs) for k in runs[0]}
        rows.append({"drones": n, "repeats": a.repeats, **med})
    if a.json:
        print(json.dumps({"machine": machine(), "load_before": load0, "window_s": a.window, "rows": rows}))
        return 0
    print(f"machine: {machine()}; load average before: {load0:.2f}")
    rt = ", single-worker ZENOH_RUNTIME" if a.single_thread_runtime else ""
    print(f"router + {a.sizes} clients, 10 Hz states ({int(rows[0]['bytes'])} B), {a.window:g} s windows, "
          f"medians of {a.repeats} runs{rt}")
    print()
    print("| drones | latency median / p99 (ms) | delivery | CPU per drone | router CPU | total CPU "
          "| machine load (1 min) |")
    print("|---|---|---|---|---|---|---|")
    for row in rows:
        print(f"| {row['drones']} | {row['lat_med_ms']:.2f} / {row['lat_p99_ms']:.2f} | "
              f"{100 * row['delivery']:.2f} % | {row['cpu_drone_pct']:.1f} % | {row['cpu_router_pct']:.1f} % | "
              f"{row['cpu_total_pct']:.0f} % | {row['load1']:.1f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
