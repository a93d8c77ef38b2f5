"""Benchmark: CPU and timing jitter of sitl_mock hosting 1, 8 and 32 vehicles in one process.

Runs ``python -m sitl_mock`` as a subprocess (as ``ptzcov sim`` does), receives every vehicle's telemetry
on its port in this process, and measures over a window: the simulator's CPU (% of one core, from
/proc), its tick lateness (p50/p99/max, from the control interface), and the achieved telemetry rates
per vehicle. Prints the machine and the median over repeats.

    python bench/sitl/run.py [--sizes 1,8,32] [--repeats 3] [--window 8] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import selectors
import signal
import socket
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))

from sitl_mock.control import ControlClient  # noqa: E402

# expected default rates (Hz) of a few streams, for the "holds its rates" check
EXPECTED = {0: 2.0, 33: 10.0, 30: 10.0, 285: 10.0}  # HEARTBEAT counts comp 1 + comp 100


def machine() -> str:
    model = "?"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{platform.node()} | {model} | {os.cpu_count()} CPUs | Python {platform.python_version()}"


def free_port_block(n: int) -> int:
    for _ in range(200):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        base = s.getsockname()[1]
        s.close()
        if base + n > 65000:
            continue
        socks = []
        try:
            for p in range(base, base + n):
                t = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(t)
                t.bind(("127.0.0.1", p))
            return base
        except OSError:
            continue
        finally:
            for t in socks:
                t.close()
    raise RuntimeError("no free port block")


def cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def run_once(n: int, window_s: float) -> dict[str, Any]:
    base = free_port_block(n)
    local = free_port_block(n)
    ctl = free_port_block(1)
    socks = []
    sel = selectors.DefaultSelector()
    for i in range(n):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        s.bind(("127.0.0.1", base + i))
        s.setblocking(False)
        sel.register(s, selectors.EVENT_READ, i)
        socks.append(s)
    proc = subprocess.Popen([sys.executable, "-m", "sitl_mock", "--instances", str(n), "--base-port", str(base),
                             "--local-port-base", str(local), "--gcs-port", "0", "--control-port", str(ctl)],
                            cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        assert proc.stdout is not None
        line = proc.stdout.readline()
        if not line.startswith("READY"):
            raise RuntimeError(f"sitl_mock did not start: {line!r}")
        time.sleep(1.0)  # settle
        for s in socks:  # what queued up while settling is not part of the window
            for _ in range(100_000):
                try:
                    s.recv(2048)
                except BlockingIOError:
                    break
        counts = [dict[int, int]() for _ in range(n)]
        with ControlClient(ctl) as cc:
            tick0 = cc.stats()["ticks"]
            c0, t0 = cpu_seconds(proc.pid), time.monotonic()
            while time.monotonic() - t0 < window_s:
                for key, _ in sel.select(timeout=0.05):
                    rs: socket.socket = key.fileobj  # type: ignore[assignment]
                    i = key.data
                    for _ in range(1000):
                        try:
                            data = rs.recv(2048)
                        except BlockingIOError:
                            break
                        if len(data) > 9 and data[0] == 0xFD:
                            mid = data[7] | (data[8] << 8) | (data[9] << 16)
                            counts[i][mid] = counts[i].get(mid, 0) + 1
            elapsed = time.monotonic() - t0
            cpu = (cpu_seconds(proc.pid) - c0) / elapsed * 100.0
            st = cc.stats(since_tick=tick0)
        rates = {mid: min(c.get(mid, 0) for c in counts) / elapsed for mid in EXPECTED}
        total = sum(sum(c.values()) for c in counts) / elapsed
        return {"vehicles": n, "cpu_pct": cpu, "lateness_p50_ms": st["lateness_p50_s"] * 1e3,
                "lateness_p99_ms": st["lateness_p99_s"] * 1e3, "lateness_max_ms": st["lateness_max_s"] * 1e3,
                "step_cost_ms": st["step_cost_mean_s"] * 1e3, "msgs_per_s_total": total,
                "min_rate_hz": {str(k): v for k, v in rates.items()},
                "rates_held": all(rates[k] >= 0.9 * EXPECTED[k] for k in EXPECTED)}
    finally:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        for s in socks:
            s.close()
        sel.close()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", default="1,8,32")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--window", type=float, default=8.0, help="seconds measured per run")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    results = []
    print(f"machine: {machine()}", file=sys.stderr)
    for n in (int(v) for v in a.sizes.split(",")):
        runs = [run_once(n, a.window) for _ in range(a.repeats)]
        med = {k: statistics.median(r[k] for r in runs) for k in
               ("cpu_pct", "lateness_p50_ms", "lateness_p99_ms", "lateness_max_ms", "step_cost_ms",
                "msgs_per_s_total")}
        med["min_rate_hz"] = {k: statistics.median(r["min_rate_hz"][k] for r in runs)
                              for k in runs[0]["min_rate_hz"]}
        med["rates_held"] = all(r["rates_held"] for r in runs)
        med["vehicles"] = n
        results.append(med)
        if not a.json:
            r = med
            print(f"{n:3d} vehicles: CPU {r['cpu_pct']:5.1f} % of a core | tick lateness p50 "
                  f"{r['lateness_p50_ms']:.2f} ms p99 {r['lateness_p99_ms']:.2f} ms max "
                  f"{r['lateness_max_ms']:.2f} ms | step {r['step_cost_ms']:.2f} ms | "
                  f"{r['msgs_per_s_total']:.0f} msg/s | slowest vehicle: GPI {r['min_rate_hz']['33']:.1f} Hz "
                  f"ATT {r['min_rate_hz']['30']:.1f} Hz HB {r['min_rate_hz']['0']:.1f} Hz | "
                  f"rates held: {r['rates_held']}  (median of {a.repeats})", flush=True)
    if a.json:
        print(json.dumps({"machine": machine(), "results": results}, indent=2))


if __name__ == "__main__":
    main()
