"""Profile a companion inside a running ``ptzcov sim`` swarm: where its CPU goes, by thread and function.

    python bench/profile/run.py [--drones 32] [--drone 12] [--seconds 20] [--rate 200] [--rate-hz 10] [--keep]

Starts the swarm bench's grid scenario (``bench/swarm/scenario.py``) with ``ptzcov sim --no-stop`` on
free ports, waits until every companion writes covering ticks, then, over the same ``--seconds``:

* CPU, voluntary context switches and run-queue wait (schedstat) per thread of every companion, from
  ``/proc/<pid>/task`` (averaged over the companions, by thread name), the machine's CPU pressure (PSI
  "some") and busy share (``companion.node.cpu_load``, what the tick-rate governor reads) and the CPU of
  every other process of the sim;
* ``py-spy record`` (``pip install py-spy``; skipped with a note if it is missing) on one companion's
  threads, aggregated here: the inclusive share of each function in that companion's busy samples of
  its main thread (the control tick), and the top leaf lines.

The sim is stopped by its pid afterwards (SIGTERM: it stops its children); ``--keep`` keeps the run
directory (flight records, logs) and prints where it is. Figures are from one run on a shared machine:
compare two versions side by side, alternating, never against a number from another day.
"""

from __future__ import annotations

import argparse
import collections
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "swarm"))

from ports import free_tcp_port, free_udp_block
from procstat import tree
from scenario import grid_scenario

from companion.node.cpu_load import CLOCK_TICK_S, CpuLoadMeter

#: py-spy frames that mean "waiting", not working
_IDLE = ("select (", "wait (threading", "_worker (concurrent", "poll (", "sleep (")


def _threads(pid: int) -> dict[int, tuple[str, float, int, float]]:
    """tid -> (thread name, cpu seconds, voluntary context switches, seconds runnable but waiting for a CPU)."""
    out: dict[int, tuple[str, float, int, float]] = {}
    try:
        tids = os.listdir(f"/proc/{pid}/task")
    except OSError:
        return out
    for tid in tids:
        base = f"/proc/{pid}/task/{tid}"
        try:
            name = Path(f"{base}/comm").read_text().strip()
            stat = Path(f"{base}/stat").read_text()
            status = Path(f"{base}/status").read_text()
            schedstat = Path(f"{base}/schedstat").read_text().split()
        except OSError:
            continue
        fields = stat[stat.rindex(")") + 2 :].split()
        vol = int(status.split("voluntary_ctxt_switches:")[1].split()[0])
        out[int(tid)] = (name, (int(fields[11]) + int(fields[12])) * CLOCK_TICK_S, vol, int(schedstat[1]) * 1e-9)
    return out


def _cpu_pressure_s() -> float | None:
    """The machine's "some" CPU pressure so far (s: time at least one task waited for a CPU), if the kernel has PSI."""
    try:
        some = Path("/proc/pressure/cpu").read_text().splitlines()[0]
    except OSError:
        return None
    return int(some.rsplit("total=", 1)[1]) * 1e-6


def _covering(records: Path, n: int) -> int:
    count = 0
    for p in records.glob("drone-*.jsonl"):
        try:
            if '"state":"covering"' in p.read_text(encoding="utf-8")[-20000:]:
                count += 1
        except OSError:
            pass
    return min(count, n)


def _aggregate(raw: Path, top: int) -> list[str]:
    """Inclusive shares of the main thread's busy samples in a py-spy ``--format raw`` file."""
    inclusive: collections.Counter[str] = collections.Counter()
    leaves: collections.Counter[str] = collections.Counter()
    busy = 0
    for line in raw.read_text(encoding="utf-8", errors="replace").splitlines():
        stack, _, count_text = line.rpartition(" ")
        if not stack or not count_text.isdigit():
            continue
        frames = stack.split(";")
        if "MainThread" not in frames[0] or len(frames) < 2 or any(m in frames[-1] for m in _IDLE):
            continue
        count = int(count_text)
        busy += count
        leaves[frames[-1]] += count
        for name in {f.split(" (")[0] for f in frames[1:]}:
            inclusive[name] += count
    if busy == 0:
        return ["(no busy samples of the main thread)"]
    lines = [f"main thread: {busy} busy samples; inclusive share of each function (the spine above the "
             f"control tick, > 90 %, left out)"]
    lines += [f"  {100 * c / busy:5.1f} %  {name}" for name, c in inclusive.most_common(top) if c <= 0.9 * busy]
    lines.append("top leaf lines")
    lines += [f"  {100 * c / busy:5.1f} %  {name}" for name, c in leaves.most_common(15)]
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--drones", type=int, default=32)
    parser.add_argument("--drone", type=int, default=None, help="the companion to sample (default: the middle one)")
    parser.add_argument("--seconds", type=float, default=20.0, help="measured window, wall seconds")
    parser.add_argument("--rate", type=int, default=200, help="py-spy samples per second")
    parser.add_argument("--top", type=int, default=40, help="functions to list")
    parser.add_argument("--start-timeout", type=float, default=150.0)
    parser.add_argument("--keep", action="store_true", help="keep the run directory")
    parser.add_argument("--rate-hz", type=float, default=None,
                        help="control rate of every companion (default: the scenario's, 10 Hz)")
    args = parser.parse_args()
    n = args.drones
    target = args.drone or (n + 1) // 2
    run_dir = Path(tempfile.mkdtemp(prefix=f"bench-profile-{n}-"))
    scenario = run_dir / f"grid-{n}.toml"
    scenario.write_text(grid_scenario(n), encoding="utf-8")
    argv = [sys.executable, "-m", "companion.cli", "sim", str(scenario), "--json", "--no-stop",
            "--duration", "100000", "--base-port", str(free_udp_block(n)),
            "--local-port-base", str(free_udp_block(n)), "--gcs-port", "0",
            "--mesh-listen", f"tcp/127.0.0.1:{free_tcp_port()}", "--run-dir", str(run_dir / "run"),
            "--sitl-param", "MPC_TKO_SPEED=3"] + (["--rate-hz", f"{args.rate_hz:g}"] if args.rate_hz else [])
    sim = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    records = run_dir / "run" / "records"
    report: list[str] = []
    try:
        deadline = time.monotonic() + args.start_timeout
        while time.monotonic() < deadline and sim.poll() is None and _covering(records, n) < n:
            time.sleep(1.0)
        if sim.poll() is not None:
            raise SystemExit(f"the sim exited during start-up (run directory {run_dir})")
        time.sleep(2.0)
        procs = tree(sim.pid)
        companions = [p.pid for p in procs if p.role == "companion"]
        config = f"drone-{target}.toml"
        sampled = next((pid for pid in companions
                        if config in Path(f"/proc/{pid}/cmdline").read_bytes().decode(errors="replace")), None)
        spy = shutil.which("py-spy")
        raw = run_dir / f"py-spy-drone-{target}.raw"
        spy_proc = None
        if spy and sampled is not None:
            spy_proc = subprocess.Popen(
                [spy, "record", "-p", str(sampled), "--duration", f"{int(args.seconds)}", "--rate", str(args.rate),
                 "--threads", "--format", "raw", "--nonblocking", "-o", str(raw)],
                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        before = {pid: _threads(pid) for pid in companions}
        others = {p.pid: p for p in procs if p.role != "companion"}
        pressure0, machine = _cpu_pressure_s(), CpuLoadMeter()
        load0 = machine()
        t0 = time.monotonic()
        time.sleep(args.seconds)
        span = time.monotonic() - t0
        pressure1, load1 = _cpu_pressure_s(), machine()
        machine.close()
        after = {pid: _threads(pid) for pid in companions}
        others_after = {p.pid: p for p in tree(sim.pid) if p.role != "companion"}
        if spy_proc is not None:
            spy_proc.wait(timeout=args.seconds + 30)
    finally:
        if sim.poll() is None:
            sim.send_signal(signal.SIGTERM)  # the sim stops every child it started, by pid
        try:
            sim.wait(timeout=60)
        except subprocess.TimeoutExpired:
            sim.kill()
            sim.wait()
    # [CPU %, wake-ups/s, ms a second runnable but waiting for a CPU]
    by_name: dict[str, list[float]] = collections.defaultdict(lambda: [0.0, 0.0, 0.0])
    for pid, threads in after.items():
        for tid, (name, cpu, vol, wait) in threads.items():
            _, cpu0, vol0, wait0 = before.get(pid, {}).get(tid, (name, cpu, vol, wait))
            by_name[name][0] += 100.0 * (cpu - cpu0) / span / len(after)
            by_name[name][1] += (vol - vol0) / span / len(after)
            by_name[name][2] += 1e3 * (wait - wait0) / span / len(after)
    report.append(f"{n} drones, {span:.0f} s window, {len(after)} companions; per companion, by thread name:")
    for name, (cpu_pct, wakeups, wait_ms) in sorted(by_name.items(), key=lambda kv: -kv[1][0]):
        report.append(f"  {cpu_pct:6.2f} % CPU  {wakeups:7.1f} wake-ups/s  {wait_ms:6.1f} ms/s waiting for a CPU"
                      f"  {name}")
    report.append(f"  {sum(c[0] for c in by_name.values()):6.2f} % CPU in all")
    if pressure0 is not None and pressure1 is not None:
        report.append(f"machine CPU pressure (some): {100.0 * (pressure1 - pressure0) / span:.1f} % of the window")
    share = load1.busy_share_since(load0)
    if share is not None:
        report.append(f"machine CPUs busy (the governor's signal): {100.0 * share:.1f} % of their time")
    report.append("the rest of the sim:")
    for pid, p in sorted(others_after.items()):
        if pid in others:
            report.append(f"  {100.0 * (p.cpu_s - others[pid].cpu_s) / span:6.2f} % CPU  {p.role}")
    if spy is None:
        report.append("py-spy not installed (pip install py-spy): no function profile")
    elif raw.exists():
        report.append(f"py-spy on drone {target} (pid {sampled}), {args.rate} Hz:")
        report += _aggregate(raw, args.top)
    print("\n".join(report))
    if args.keep:
        print(f"run directory: {run_dir}")
    else:
        shutil.rmtree(run_dir, ignore_errors=True)


if __name__ == "__main__":
    main()
