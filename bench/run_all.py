"""Run every benchmark and refresh its section of docs/benchmarks.md.

    python bench/run_all.py [--only gradient,tick,mesh,swarm] [--quick] [--swarm-repeats 3] [--no-write]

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
import statistics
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
    cmd = f"python bench/tick/run.py --ticks {ticks} --loop locked  # and again with --loop grid, triggered"
    runs = {loop: json.loads(_run(["bench/tick/run.py", "--ticks", str(ticks), "--json", "--loop", loop], 900)
                             .strip().splitlines()[-1]) for loop in ("locked", "grid", "triggered")}
    r = runs["locked"]
    rows = "".join(
        f"| telemetry on the socket → setpoint on the wire: {v['loop']} | {v.get('latency_ms_median', '–')} ms "
        f"| {v.get('latency_ms_p99', '–')} ms | {v.get('latency_ms_max', '–')} ms | {v.get('latency_samples', 0)} |\n"
        for v in runs.values())
    return _header(cmd) + (
        "\n| measure | median | p99 | max | samples |\n|---|---|---|---|---|\n"
        f"| tick compute (footprint + controller step), {r['neighbours_given']} neighbours given, "
        f"{r['coverage_neighbours_median']:g} overlapping | {r['compute_ms_median']} ms | {r['compute_ms_p99']} ms "
        f"| {r['compute_ms_max']} ms | {r['ticks']} |\n"
        f"| the same, CPU time of the thread (not inflated by other processes) | {r['compute_cpu_ms_median']} ms "
        f"| {r['compute_cpu_ms_p99']} ms | | {r['ticks']} |\n" + rows)


def mesh(quick: bool) -> str:
    window = 5 if quick else 10
    cmd = f"python bench/mesh/run.py --sizes 4,16,32 --repeats 1 --window {window} --single-thread-runtime"
    out = _run(["bench/mesh/run.py", "--sizes", "4,16,32", "--repeats", "1", "--window", str(window),
                "--single-thread-runtime"], 1800)
    return _header(cmd) + "\n" + "\n".join(out.splitlines()[1:]).strip() + "\n"


def _median(rows: list[dict[str, Any]], key: str) -> float:
    return float(statistics.median(float(r[key]) for r in rows))


def _swarm_row(n: int, runs: list[dict[str, Any]]) -> str:
    """One table row for the runs of one swarm size: medians, and in brackets the worst run of the ones
    that have a target (tick rates, gaps, CPU)."""
    ok = [r for r in runs if "cpu_pct" in r]
    if not ok:
        return f"| {n} | 0 of {len(runs)} | failed: {runs[0].get('error', '?')[:200]} |" + " |" * 13
    med = lambda k: _median(ok, k)  # noqa: E731
    worst = lambda k, f=max: f(float(r[k]) for r in ok)  # noqa: E731
    parts = {k: _median([r["cpu_pct"] for r in ok], k) for k in ("companion", "sitl_mock", "router", "sim")
             if all(k in r["cpu_pct"] for r in ok)}
    failed = f", {len(runs) - len(ok)} failed" if len(ok) < len(runs) else ""
    timed = [r for r in ok if "telemetry_to_setpoint_ms_p99" in r]
    latency = (f"{_median(timed, 'telemetry_to_setpoint_ms_median'):.1f} / "
               f"{_median(timed, 'telemetry_to_setpoint_ms_p99'):.1f} "
               f"({max(float(r['telemetry_to_setpoint_ms_p99']) for r in timed):.1f}) ms") if timed else "–"
    return (
        f"| {n} | {len(ok)}{failed} | {min(int(r.get('covering', 0)) for r in ok)} / {n} "
        f"| {100 * med('tick_rate_ok_fraction'):.0f} % ({100 * worst('tick_rate_ok_fraction', min):.0f} %) "
        f"| {med('tick_rate_hz_min'):.2f} ({worst('tick_rate_hz_min', min):.2f}) / {med('tick_rate_hz_median'):.2f} "
        f"| {med('max_tick_interval_s'):.3f} ({worst('max_tick_interval_s'):.3f}) s "
        f"| {med('max_setpoint_gap_s'):.3f} ({worst('max_setpoint_gap_s'):.3f}) s "
        f"| {latency} "
        f"| {med('cpu_pct_total'):.0f} % ({worst('cpu_pct_total'):.0f} %) "
        f"| {parts.get('companion', 0):.0f} / {parts.get('sitl_mock', 0):.1f} / {parts.get('router', 0):.1f} / "
        f"{parts.get('sim', 0):.1f} % | {med('companion_cpu_pct_median'):.2f} / {worst('companion_cpu_pct_max'):.2f} % "
        f"| {med('pss_mb_total'):.0f} MB | {med('companion_rss_mb_median'):.0f} MB | {med('start_s'):.0f} s "
        f"| {int(sum(int(r.get('violations', 0)) for r in ok))} | {med('load_avg_1m'):.1f} |")


def swarm(quick: bool, sizes: str, repeats: int) -> str:
    window = 10 if quick else 20
    cmd = f"python bench/swarm/run.py --sizes {sizes} --window {window} --repeats {repeats}"
    out = _run(["bench/swarm/run.py", "--sizes", sizes, "--window", str(window), "--repeats", str(repeats)],
               3600 * repeats)
    rows = [json.loads(line) for line in out.splitlines() if line.startswith("{")]
    by_size: dict[int, list[dict[str, Any]]] = {}
    for r in rows:
        by_size.setdefault(int(r["drones"]), []).append(r)
    lines = [f"Medians of {repeats} runs per size; in brackets the worst run.", "",
             "| drones | runs | covering (fewest) | companions at ≥ 95 % of the nominal 10 Hz "
             "| tick rate min / median (Hz) | largest tick interval | largest setpoint gap "
             "| telemetry → setpoint median / p99 (all ticks) | CPU total "
             "| companions / vehicle model / router / sim | CPU per companion median / max | PSS total "
             "| RSS per companion | start-up | violations (all runs) | load |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    lines += [_swarm_row(n, runs) for n, runs in by_size.items()]
    raw = "\n".join(json.dumps(r) for r in rows)
    details = f"<details><summary>raw (one line per run)</summary>\n\n```\n{raw}\n```\n</details>\n"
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
    ap.add_argument("--swarm-repeats", type=int, default=3, help="runs per swarm size (medians are shown)")
    ap.add_argument("--no-write", action="store_true", help="print only")
    a = ap.parse_args()
    print(f"machine: {machine()}; load average {os.getloadavg()[0]:.1f}", flush=True)
    jobs: dict[str, Any] = {"gradient": lambda: gradient(a.quick), "tick": lambda: tick(a.quick),
                            "mesh": lambda: mesh(a.quick),
                            "swarm": lambda: swarm(a.quick, a.swarm_sizes, a.swarm_repeats)}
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
