"""Soak: N drones under ``ptzcov sim`` for a long run; memory growth per process, control-loop overruns and
setpoint gaps.

    python bench/soak/run.py                          # 10 drones, 20 simulated minutes, real time
    python bench/soak/run.py --drones 4 --duration-s 60 --speed 2 --json

Pass conditions (exit 0, else 1): every process's resident memory grows < 10 % from the end of warm-up
(``--warmup-frac`` of the run) to the end; control-loop overruns < 1 % of ticks on every companion after the same
warm-up (from the ``stats`` lines of the flight records); no setpoint gap > 0.5 s (the sim's summary: the vehicle's own
time since the last setpoint while in OFFBOARD and the companion's measured stream gap). Prints the medians
over processes / drones, the worst values and the machine.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import random
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]
MEMORY_GROWTH_MAX = 0.10
OVERRUN_MAX = 0.01
GAP_MAX_S = 0.5


def scenario_toml(n: int) -> str:
    """N drones in a grid 25 m apart at 30–40 m over a 400 m square with two hot spots."""
    side = max(1, int(n ** 0.5 + 0.999))
    lines = ['name = "soak"', "[region]", "polygon = [[-200, -200], [200, -200], [200, 200], [-200, 200]]",
             "[[density.gaussian]]", "weight = 1.0", "center = [60.0, 40.0]", "scale = [50.0, 40.0]",
             "[[density.gaussian]]", "weight = 0.7", "center = [-70.0, -50.0]", "scale = [40.0, 50.0]",
             "[objective]", "baseline = 1000.0"]
    for k in range(n):
        x, y = 25.0 * (k % side - side / 2), 25.0 * (k // side - side / 2)
        lines += ["[[drone]]", f"id = {k + 1}", f"x = {x:.1f}", f"y = {y:.1f}", f"z = {30.0 + 2.0 * (k % 6):.1f}"]
    return "\n".join(lines) + "\n"


def _port_free(port: int, kind: int) -> bool:
    with socket.socket(socket.AF_INET, kind) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def free_block(n: int, tries: int = 200) -> int:
    """A base port with n consecutive free UDP ports (random in 30000–55000)."""
    for _ in range(tries):
        base = random.randrange(30000, 55000 - n)
        if all(_port_free(base + i, socket.SOCK_DGRAM) for i in range(n)):
            return base
    raise RuntimeError("no block of free ports")


def descendants(pid: int) -> list[int]:
    """Every live descendant of pid (from /proc)."""
    parent: dict[int, int] = {}
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                fields = (d / "stat").read_text().rsplit(")", 1)[1].split()
                parent[int(d.name)] = int(fields[1])
            except (OSError, IndexError, ValueError):
                continue
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        kids = [c for c, pp in parent.items() if pp == p]
        out += kids
        todo += kids
    return out


def rss_kib(pid: int) -> int | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        return None
    return None


def name_of(pid: int) -> str:
    try:
        argv = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
    except OSError:
        return str(pid)
    text = [a.decode(errors="replace") for a in argv if a]
    for key in ("sitl_mock", "mesh.router"):
        if key in text:
            return key
    if "--config" in text:
        return Path(text[text.index("--config") + 1]).stem
    return " ".join(text[1:3])


def run(args: argparse.Namespace) -> dict[str, Any]:
    work = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="ptzcov-soak-"))
    work.mkdir(parents=True, exist_ok=True)
    scen = work / "soak.toml"
    scen.write_text(scenario_toml(args.drones))
    n = args.drones
    base, local = free_block(n), free_block(n)
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        mesh_port = s.getsockname()[1]
    argv = [sys.executable, "-m", "companion.cli", "sim", str(scen), "--json", "--no-stop",
            "--duration", f"{args.duration_s:g}", "--speed", f"{args.speed:g}", "--run-dir", str(work / "run"),
            "--mesh-listen", f"tcp/127.0.0.1:{mesh_port}", "--base-port", str(base), "--local-port-base",
            str(local), "--gcs-port", "0", "--sitl-param", "MPC_TKO_SPEED=3"]
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    wall_budget = args.duration_s / args.speed * 1.5 + 180.0
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=open(work / "sim.stderr", "wb"),  # noqa: SIM115
                            env=env, cwd=ROOT, start_new_session=True)
    t0 = time.monotonic()
    first: dict[int, tuple[str, int]] = {}
    last: dict[int, tuple[str, int]] = {}
    warm_s = args.duration_s / args.speed * args.warmup_frac
    covering_since: float | None = None
    try:
        while proc.poll() is None and time.monotonic() - t0 < wall_budget:
            time.sleep(min(args.sample_s, 1.0))
            records = list((work / "run" / "records").glob("*.jsonl")) if (work / "run").exists() else []
            if covering_since is None and len(records) >= n and all(_has_ticks(r) for r in records):
                covering_since = time.monotonic()
            if covering_since is None or time.monotonic() - covering_since < warm_s:
                continue
            for pid in descendants(proc.pid):
                kib = rss_kib(pid)
                if kib is None:
                    continue
                entry = (name_of(pid), kib)
                first.setdefault(pid, entry)
                last[pid] = entry
        out, _ = proc.communicate(timeout=max(10.0, wall_budget - (time.monotonic() - t0)))
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGTERM)
            proc.wait(30)
    summary = json.loads(out.decode() or "{}") if out else {}
    return evaluate(args, summary, first, last, work)


def _has_ticks(path: Path) -> bool:
    try:
        with path.open() as f:
            return any('"type":"tick"' in line for line in f)
    except OSError:
        return False


def evaluate(args: argparse.Namespace, summary: dict[str, Any], first: dict[int, tuple[str, int]],
             last: dict[int, tuple[str, int]], work: Path) -> dict[str, Any]:
    growth = {f"{first[p][0]}[{p}]": (last[p][1] - first[p][1]) / first[p][1] for p in first if first[p][1] > 0}
    overruns: dict[str, float] = {}
    for rec_path in sorted((work / "run" / "records").glob("*.jsonl")):
        stats = [json.loads(line) for line in rec_path.read_text().splitlines() if '"type":"stats"' in line]
        if len(stats) >= 4:  # after warm-up (start-up, take-off and the first map are not steady state)
            base = stats[int(len(stats) * args.warmup_frac)]
            ticks = stats[-1]["ticks"] - base["ticks"]
            if ticks > 0:
                overruns[rec_path.stem] = (stats[-1]["overruns"] - base["overruns"]) / ticks
    gaps = {str(d["id"]): float(d["max_setpoint_gap_s"]) for d in summary.get("drones", [])}
    ok = {
        "memory_growth_under_10pct": bool(growth) and max(growth.values()) < MEMORY_GROWTH_MAX,
        "overruns_under_1pct": len(overruns) == args.drones and max(overruns.values()) < OVERRUN_MAX,
        "no_setpoint_gap_over_0.5s": len(gaps) == args.drones and max(gaps.values()) <= GAP_MAX_S,
    }
    return {
        "drones": args.drones, "duration_s": args.duration_s, "speed": args.speed,
        "achieved_speed": summary.get("speed"), "sim_time_s": summary.get("sim_time_s"),
        "memory_growth": {"median": _median(growth), "max": max(growth.values(), default=None), "per_process": growth},
        "overrun_ratio": {"median": _median(overruns), "max": max(overruns.values(), default=None),
                          "per_drone": overruns},
        "max_setpoint_gap_s": {"median": _median(gaps), "max": max(gaps.values(), default=None)},
        "violations": summary.get("violations", []),
        "ok": ok, "passed": all(ok.values()), "run_dir": str(work / "run"),
        "machine": {"cpu": platform.processor() or platform.machine(), "cores": os.cpu_count(),
                    "python": platform.python_version(), "system": f"{platform.system()} {platform.release()}",
                    "load_avg_1min": round(os.getloadavg()[0], 1)},
    }


def _median(d: dict[str, float]) -> float | None:
    return statistics.median(d.values()) if d else None


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--drones", type=int, default=10)
    ap.add_argument("--duration-s", type=float, default=1200.0, help="simulated seconds (default 20 min)")
    ap.add_argument("--speed", type=float, default=1.0, help="ptzcov sim --speed")
    ap.add_argument("--warmup-frac", type=float, default=0.25, help="share of the covering time before the "
                    "memory baseline is taken")
    ap.add_argument("--sample-s", type=float, default=5.0, help="memory sampling period (wall s, at most 1 s "
                    "between checks)")
    ap.add_argument("--out", default=None, help="work directory (default: a new temporary one)")
    ap.add_argument("--json", action="store_true", help="print the result as JSON")
    args = ap.parse_args(argv)
    res = run(args)
    if args.json:
        print(json.dumps(res, indent=1))
    else:
        m = res["machine"]
        print(f"soak: {res['drones']} drones, {res['duration_s']:g} sim s at --speed {res['speed']:g} "
              f"(achieved {res['achieved_speed']}); machine: {m['cpu']}, {m['cores']} cores, {m['system']}, "
              f"Python {m['python']}, load {m['load_avg_1min']}")
        for key, unit in (("memory_growth", ""), ("overrun_ratio", ""), ("max_setpoint_gap_s", " s")):
            print(f"  {key}: median {res[key]['median']}{unit}, max {res[key]['max']}{unit}")
        print(f"  violations: {len(res['violations'])}; checks: {res['ok']}; run: {res['run_dir']}")
    return 0 if res["passed"] else 1


if __name__ == "__main__":
    sys.exit(main())
