"""Benchmark: ``ptzcov sim`` with N drones — tick rates, setpoint gaps, CPU and memory per process.

    python bench/swarm/run.py [--sizes 4,16,32,64] [--window 20] [--repeats 1] [--json] [--keep]

For each N: a grid scenario (``scenario.grid_scenario``), ``ptzcov sim --no-stop`` on free ports. Once every
companion writes covering ticks to its flight record, CPU times of every process in the sim's tree are
sampled, again ``--window`` wall seconds later (memory then too), and the sim is stopped (SIGTERM: it
stops its children by pid and prints its summary). From the flight records (simulated time): each
companion's achieved tick rate over the common covering window and its largest tick interval; from the
summary: the largest setpoint gap (vehicle side and the companion's stream), violations; from the covering
ticks in that window: the telemetry-to-setpoint latency (the position datagram's kernel arrival stamp on
the companion's socket to that tick's setpoint on the wire), median and p99 over all companions' ticks.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

from ports import free_tcp_port, free_udp_block
from procstat import load_average, memory_kb, tree
from scenario import grid_scenario

NOMINAL_HZ = 10.0


def _ticks(record: Path) -> list[tuple[float, float | None]]:
    """(t, telemetry_to_setpoint_ms) of every covering tick in a flight record (a torn last line skipped;
    the latency is None where the link has no arrival stamps)."""
    out = []
    try:
        lines = record.read_text(encoding="utf-8").splitlines()
    except OSError:
        return []
    for line in lines:
        if '"tick"' not in line:
            continue
        try:
            d = json.loads(line)
        except ValueError:
            continue
        if d.get("kind", d.get("type")) == "tick" or "cmd" in d:
            latency = d.get("telemetry_to_setpoint_ms")
            out.append((float(d["t"]), None if latency is None else float(latency)))
    return out


def _covering(records: Path, n: int) -> int:
    return sum(1 for p in records.glob("drone-*.jsonl") if '"tick"' in _head(p))


def _head(p: Path) -> str:
    try:
        with p.open(encoding="utf-8") as f:
            return f.read(200_000)
    except OSError:
        return ""


def run_once(n: int, window_s: float, speed: float, start_timeout_s: float,
             rate_hz: float | None = None, keep: bool = False) -> dict[str, Any]:
    """One run of ``n`` drones; its run directory (flight records, logs) is removed unless ``keep``."""
    result: dict[str, Any] = {}
    run_dir = Path(tempfile.mkdtemp(prefix=f"bench-swarm-{n}-"))
    try:
        result = _measure(run_dir, n, window_s, speed, start_timeout_s, rate_hz)
    finally:
        if keep:
            result["run_dir"] = str(run_dir)
        else:
            shutil.rmtree(run_dir, ignore_errors=True)
    return result


def _measure(run_dir: Path, n: int, window_s: float, speed: float, start_timeout_s: float,
             rate_hz: float | None) -> dict[str, Any]:
    scenario = run_dir / f"grid-{n}.toml"
    scenario.write_text(grid_scenario(n), encoding="utf-8")
    argv = [sys.executable, "-m", "companion.cli", "sim", str(scenario), "--json", "--no-stop",
            "--duration", "100000", "--speed", f"{speed:g}", "--base-port", str(free_udp_block(n)),
            "--local-port-base", str(free_udp_block(n)), "--gcs-port", "0",
            "--mesh-listen", f"tcp/127.0.0.1:{free_tcp_port()}", "--run-dir", str(run_dir / "run"),
            "--sitl-param", "MPC_TKO_SPEED=3"] + (["--rate-hz", f"{rate_hz:g}"] if rate_hz else [])
    nominal_hz = rate_hz or NOMINAL_HZ
    wall0 = time.monotonic()
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "COLUMNS": "160"})
    records = run_dir / "run" / "records"
    result: dict[str, Any] = {"drones": n, "speed": speed, "nominal_tick_hz": nominal_hz}
    try:
        deadline = time.monotonic() + start_timeout_s
        while time.monotonic() < deadline and proc.poll() is None and _covering(records, n) < n:
            time.sleep(1.0)
        if proc.poll() is not None:
            tail = proc.stderr.read()[-1500:] if proc.stderr else ""
            raise RuntimeError(f"{n} drones: the sim exited during start-up: {tail}")
        # measured even if some never cover (a failed take-off): the table says how many did
        result["covering_at_start"] = _covering(records, n)
        result["start_s"] = round(time.monotonic() - wall0, 1)
        time.sleep(2.0)  # let the last companion's first ticks pass
        t_a, before = time.monotonic(), {p.pid: p for p in tree(proc.pid)}
        time.sleep(window_s)
        t_b, after = time.monotonic(), tree(proc.pid)
        mem = {p.pid: memory_kb(p.pid) for p in after}
        result["load_avg_1m"] = load_average()
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)  # the sim stops every child it started, by pid
        try:
            out, err = proc.communicate(timeout=60)
        except subprocess.TimeoutExpired:
            proc.kill()
            out, err = proc.communicate()
    span = t_b - t_a
    roles: dict[str, list[tuple[float, int, int]]] = {}
    for p in after:
        if p.pid in before:
            cpu = 100.0 * (p.cpu_s - before[p.pid].cpu_s) / span
            roles.setdefault(p.role, []).append((cpu, *mem[p.pid]))
    result["cpu_pct"] = {r: round(sum(c for c, _, _ in v), 1) for r, v in roles.items()}
    result["cpu_pct_total"] = round(sum(result["cpu_pct"].values()), 1)
    comp = roles.get("companion", [])
    result["companion_cpu_pct_median"] = round(statistics.median(c for c, _, _ in comp), 2) if comp else None
    result["companion_cpu_pct_max"] = round(max(c for c, _, _ in comp), 2) if comp else None
    result["pss_mb"] = {r: round(sum(p for _, _, p in v) / 1024, 1) for r, v in roles.items()}
    result["pss_mb_total"] = round(sum(result["pss_mb"].values()), 1)
    result["companion_rss_mb_median"] = round(statistics.median(r for _, r, _ in comp) / 1024, 1) if comp else None
    # tick rates over the common covering window (simulated time; the records' clock)
    ticks = {p.stem: _ticks(p) for p in sorted(records.glob("drone-*.jsonl"))}
    firsts = [v[0][0] for v in ticks.values() if v] or [0.0]
    lasts = [v[-1][0] for v in ticks.values() if v] or [0.0]
    lo, hi = max(firsts) + 2.0, min(lasts)
    rates, intervals, latencies = [], [], []
    for k in range(1, n + 1):  # a companion without a record or ticks counts as 0 Hz
        v = ticks.get(f"drone-{k}", [])
        ts = [t for t, _ in v if lo <= t <= hi]
        latencies += [ms for t, ms in v if lo <= t <= hi and ms is not None]
        rates.append((len(ts) - 1) / (ts[-1] - ts[0]) if len(ts) > 1 and ts[-1] > ts[0] else 0.0)
        intervals.append(max((b - a for a, b in itertools.pairwise(ts)), default=float("inf")))
    result["window_sim_s"] = round(hi - lo, 1)
    result["tick_rate_hz_min"] = round(min(rates), 2)
    result["tick_rate_hz_median"] = round(statistics.median(rates), 2)
    result["tick_rate_ok_fraction"] = round(sum(r >= 0.95 * nominal_hz for r in rates) / len(rates), 3)
    result["max_tick_interval_s"] = round(max(intervals), 3)
    result["covering"] = sum(1 for v in ticks.values() if v)
    if latencies:  # position on the companion's socket -> its setpoint on the wire, every covering tick
        latencies.sort()
        result["telemetry_to_setpoint_ms_median"] = round(statistics.median(latencies), 2)
        result["telemetry_to_setpoint_ms_p99"] = round(latencies[min(len(latencies) - 1,
                                                                     int(0.99 * len(latencies)))], 2)
        result["telemetry_to_setpoint_samples"] = len(latencies)
    try:
        summary = json.loads(out)
        drones = summary["drones"]
        gaps = [float(d["max_setpoint_gap_s"]) for d in drones]
        result["max_setpoint_gap_s"] = max(gaps)
        # the worst drone is one sample of a tail; these say how the swarm as a whole fared
        result["setpoint_gap_s_drone_median"] = round(statistics.median(gaps), 4)
        result["drones_with_gap_over_0_3_s"] = sum(g > 0.3 for g in gaps)
        result["violations"] = len(summary.get("violations", []))
        result["sim_speed"] = summary.get("speed")
    except (ValueError, KeyError):
        result["error"] = err[-1500:]
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="4,16,32,64")
    parser.add_argument("--window", type=float, default=20.0, help="measured window, wall seconds")
    parser.add_argument("--repeats", type=int, default=1)
    parser.add_argument("--speed", type=float, default=1.0)
    parser.add_argument("--rate-hz", type=float, default=None,
                        help="control rate of every companion (default: the scenario's, 10 Hz)")
    parser.add_argument("--start-timeout", type=float, default=150.0)
    parser.add_argument("--json", action="store_true", help="one JSON object per run on stdout")
    parser.add_argument("--keep", action="store_true",
                        help="keep each run's directory (flight records, logs; its path is in the result)")
    args = parser.parse_args()
    for n in (int(s) for s in args.sizes.split(",")):
        for _ in range(args.repeats):
            try:
                r = run_once(n, args.window, args.speed, args.start_timeout, args.rate_hz, args.keep)
            except RuntimeError as exc:
                r = {"drones": n, "error": str(exc)}
            print(json.dumps(r), flush=True)


if __name__ == "__main__":
    main()
