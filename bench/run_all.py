"""Run every benchmark and refresh its section of docs/benchmarks.md.

    python bench/run_all.py [--only gradient,tick,mesh,swarm] [--quick] [--no-write]

Sections of docs/benchmarks.md between ``<!-- bench:NAME -->`` and ``<!-- /bench:NAME -->`` are replaced
with the fresh output (machine, load average, command, table); everything else in the file (targets,
analysis) is left as written. ``--quick`` shortens every window (for a smoke run; say so when quoting).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "benchmarks.md"


def machine() -> str:
    model = "?"
    with open("/proc/cpuinfo") as f:
        for line in f:
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    import numpy

    return (f"{model}, {os.cpu_count()} cores, {platform.system()} {platform.release()}, Python "
            f"{platform.python_version()}, numpy {numpy.__version__}")


def _run(argv: list[str], timeout_s: float) -> str:
    env = dict(os.environ, PYTHONPATH=str(ROOT), OPENBLAS_NUM_THREADS="1")
    out = subprocess.run([sys.executable, *argv], cwd=ROOT, env=env, capture_output=True, text=True,
                         timeout=timeout_s, check=False)
    if out.returncode != 0:
        raise RuntimeError(f"{' '.join(argv)} failed ({out.returncode}): {out.stderr[-2000:]}")
    return out.stdout


def _header(cmd: str) -> str:
    return (f"```\n{cmd}\nmachine: {machine()}\nmeasured {time.strftime('%Y-%m-%d %H:%M')}, load average "
            f"(1 min) at start {os.getloadavg()[0]:.1f}\n```\n")


def gradient(quick: bool) -> str:
    repeats = 50 if quick else 200
    cmd = f"python bench/gradient/run.py --repeats {repeats}"
    out = _run(["bench/gradient/run.py", "--repeats", str(repeats)], 1800)
    table = "\n".join(line for line in out.splitlines() if line.startswith("|"))
    return _header(cmd) + "\n" + table + "\n"


def tick(quick: bool) -> str:
    ticks = 100 if quick else 600
    cmd = f"python bench/tick/run.py --ticks {ticks}  # and again with --grid"
    r = json.loads(_run(["bench/tick/run.py", "--ticks", str(ticks), "--json"], 900).strip().splitlines()[-1])
    g = json.loads(_run(["bench/tick/run.py", "--ticks", str(ticks), "--json", "--grid"], 900)
                   .strip().splitlines()[-1])
    return _header(cmd) + (
        "\n| measure | median | p99 | max | samples |\n|---|---|---|---|---|\n"
        f"| tick compute (footprint + controller step), {r['neighbours_given']} neighbours given, "
        f"{r['coverage_neighbours_median']:g} overlapping | {r['compute_ms_median']} ms | {r['compute_ms_p99']} ms "
        f"| {r['compute_ms_max']} ms | {r['ticks']} |\n"
        f"| the same, CPU time of the thread (not inflated by other processes) | {r['compute_cpu_ms_median']} ms "
        f"| {r['compute_cpu_ms_p99']} ms | | {r['ticks']} |\n"
        f"| telemetry on the socket → setpoint on the wire, loop triggered by the position (tick_on_telemetry) "
        f"| {r.get('latency_ms_median', '–')} ms | {r.get('latency_ms_p99', '–')} ms | "
        f"| {r.get('latency_samples', 0)} |\n"
        f"| fixed 10 Hz grid (the default loop): telemetry *decoded* → setpoint on the wire (the position also "
        f"waited 0–100 ms in the socket) | {g.get('latency_ms_median', '–')} ms | {g.get('latency_ms_p99', '–')} ms | "
        f"| {g.get('latency_samples', 0)} |\n")


def mesh(quick: bool) -> str:
    window = 5 if quick else 10
    cmd = f"python bench/mesh/run.py --sizes 4,16,32 --repeats 1 --window {window} --single-thread-runtime"
    out = _run(["bench/mesh/run.py", "--sizes", "4,16,32", "--repeats", "1", "--window", str(window),
                "--single-thread-runtime"], 1800)
    return _header(cmd) + "\n" + "\n".join(out.splitlines()[1:]).strip() + "\n"


def swarm(quick: bool, sizes: str) -> str:
    window = 10 if quick else 20
    cmd = f"python bench/swarm/run.py --sizes {sizes} --window {window}"
    out = _run(["bench/swarm/run.py", "--sizes", sizes, "--window", str(window)], 3600)
    rows = [json.loads(line) for line in out.splitlines() if line.startswith("{")]
    lines = ["| drones | covering | companions at ≥ 95 % of the nominal 10 Hz | tick rate min / median (Hz) "
             "| largest tick interval "
             "| largest setpoint gap | CPU total | companions / vehicle model / router / sim | CPU per companion "
             "median / max | PSS total | RSS per companion | start-up | sim speed | load |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        if "error" in r and "cpu_pct" not in r:
            lines.append(f"| {r['drones']} | failed: {r['error'][:200]} |" + " |" * 12)
            continue
        c = r["cpu_pct"]
        lines.append(
            f"| {r['drones']} | {r.get('covering', '?')} / {r['drones']} | {100 * r['tick_rate_ok_fraction']:.0f} % "
            f"| {r['tick_rate_hz_min']} / "
            f"{r['tick_rate_hz_median']} | {r['max_tick_interval_s']} s | {r.get('max_setpoint_gap_s', '?')} s | "
            f"{r['cpu_pct_total']:.0f} % | {c.get('companion', 0):.0f} / {c.get('sitl_mock', 0):.1f} / "
            f"{c.get('router', 0):.1f} / {c.get('sim', 0):.1f} % | {r['companion_cpu_pct_median']} / "
            f"{r['companion_cpu_pct_max']} % | {r['pss_mb_total']:.0f} MB | {r['companion_rss_mb_median']} MB | "
            f"{r['start_s']} s | {r.get('sim_speed')} | {r['load_avg_1m']:.1f} |")
    raw = "\n".join(json.dumps(r) for r in rows)
    details = f"<details><summary>raw</summary>\n\n```\n{raw}\n```\n</details>\n"
    return _header(cmd) + "\n" + "\n".join(lines) + "\n\n" + details


def write_section(name: str, body: str) -> None:
    text = DOC.read_text(encoding="utf-8") if DOC.exists() else "# Benchmarks\n"
    start, end = f"<!-- bench:{name} -->", f"<!-- /bench:{name} -->"
    block = f"{start}\n{body.rstrip()}\n{end}"
    if start in text and end in text:
        text = re.sub(re.escape(start) + r".*?" + re.escape(end), lambda _: block, text, flags=re.S)
    else:
        text = text.rstrip() + f"\n\n## {name} (generated)\n\n{block}\n"
    DOC.write_text(text, encoding="utf-8")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", default="gradient,tick,mesh,swarm")
    ap.add_argument("--quick", action="store_true", help="short windows (smoke run)")
    ap.add_argument("--swarm-sizes", default="4,16,32,64")
    ap.add_argument("--no-write", action="store_true", help="print only")
    a = ap.parse_args()
    print(f"machine: {machine()}; load average {os.getloadavg()[0]:.1f}", flush=True)
    jobs: dict[str, Any] = {"gradient": lambda: gradient(a.quick), "tick": lambda: tick(a.quick),
                            "mesh": lambda: mesh(a.quick), "swarm": lambda: swarm(a.quick, a.swarm_sizes)}
    for name in a.only.split(","):
        t0 = time.monotonic()
        try:
            body = jobs[name]()
        except (RuntimeError, subprocess.TimeoutExpired) as exc:
            body = f"not measured: {exc}\n"
        print(f"\n## {name} ({time.monotonic() - t0:.0f} s)\n{body}", flush=True)
        if not a.no_write:
            write_section(name, body)


if __name__ == "__main__":
    main()
