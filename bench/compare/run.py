"""A/B benchmark: the code of two git revisions side by side, runs alternating, and issue 20's no-regression rules.

    python bench/compare/run.py --before REV [--after REV] [--runs 5] [--order abba] [--json] [--out DIR]
        [--swarm-sizes 32,4] [--swarm-window 20] [--latency-at 4]
        [--soak-drones 4] [--soak-duration-s 120] [--soak-speed 1] [--no-soak]

Each revision is exported (``git archive``, nothing in the repository or its index changes) into a temporary
directory (removed at the end unless ``--keep-trees``) and runs its *own* ``bench/swarm/run.py`` and
``bench/soak/run.py`` with its own code: the children run with that tree as their working directory and
``PYTHONPATH`` (the venv's editable install is a meta-path finder appended after the path finder, so the path
wins; a probe checks that ``companion``, ``mesh``, ``sitl_mock`` and ``gimbal`` resolve into the side's tree in
script, ``-m`` and bare-``PYTHONPATH`` mode and stops with exit status 2 if any does not).

Per benchmark (the swarm bench at each of ``--swarm-sizes``, then the soak), ``--runs`` runs per side,
alternating before/after (``abba``: AB BA AB ..., or ``abab``). Right before each run, in this process, a
fixed pure-Python loop is timed (wall and CPU): the machine's speed, reported per run and as medians per side,
so that figures of two days can be compared (``cpu_pct_total`` is also shown scaled to a calibration of
0.2 s). The rules (every one must pass, with at least 5 runs per side, for "accepted"):

- largest setpoint gap, median over runs: after ≤ before × 1.10; and no run of the after side over 0.5 s
  (before-side runs over 0.5 s are counted, not held against the change);
- total CPU (the swarm bench's ``cpu_pct_total``), median over runs: after ≤ before × 1.05 (the soak measures
  no CPU: n/a);
- telemetry-to-setpoint latency at ``--latency-at`` drones (median over runs of each run's median, and of each
  run's p99): after ≤ before × 1.05 + 0.5 ms (median), after ≤ before × 1.10 + 1.0 ms (p99).

Output: a markdown table per benchmark and metric (before median, after median, change, rule, verdict), a
per-run table, the raw per-run JSON lines and the machine line; with ``--json`` one JSON object instead.
``--out DIR`` keeps ``runs.jsonl`` (appended as each run ends), ``report.md``, ``report.json`` and each run's
stdout/stderr. Exit status: 0 accepted, 1 not accepted, 2 the comparison could not be set up.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import shutil
import signal
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from types import FrameType
from typing import Any

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO / "bench"))
import run_all  # noqa: E402  (bench/run_all.py: the machine line every bench prints)

PACKAGES = ("companion", "mesh", "sitl_mock", "gimbal")
SIDES = ("before", "after")

#: the calibration loop's iteration count: never change it, or calibrations of different days stop comparing
CALIB_ITERATIONS = 1_200_000
#: the scale of the normalised CPU figure (cpu % × this / the run's calibration): a nominal loop time (this VM's
#: loop took 0.111–0.187 s on 2026-12-21), fixed so that normalised figures of different days compare
CALIB_REFERENCE_S = 0.2

MIN_RUNS = 5
GAP_RISE_MAX = 0.10  # median largest setpoint gap may rise by 10 %
GAP_LIMIT_S = 0.5  # no after-side run over this
CPU_RISE_MAX = 0.05  # median cpu_pct_total may rise by 5 %
LAT_MEDIAN_REL, LAT_MEDIAN_ABS_MS = 0.05, 0.5  # after ≤ before × (1 + rel) + abs
LAT_P99_REL, LAT_P99_ABS_MS = 0.10, 1.0

PASS, FAIL, NA, INFO, INCOMPLETE = "pass", "FAIL", "n/a", "info", "incomplete"
OK_VERDICTS = frozenset({PASS, NA, INFO})


# ---------------------------------------------------------------------------------------------------------------
# statistics and verdicts (pure)


def median(values: Sequence[float | None]) -> float | None:
    """The median of the values that are not None; None if there are none."""
    xs = [float(v) for v in values if v is not None]
    return statistics.median(xs) if xs else None


def change_pct(before: float | None, after: float | None) -> float | None:
    """(after - before) / before in %; None if either is missing or before is 0."""
    if before is None or after is None or before == 0:
        return None
    return 100.0 * (after - before) / before


def rises_at_most(before: float, after: float, frac: float) -> bool:
    """after ≤ before × (1 + frac)."""
    return after <= before * (1.0 + frac)


def no_worse(before: float, after: float, rel: float, abs_: float) -> bool:
    """after ≤ before × (1 + rel) + abs_ (a relative and an absolute allowance for noise)."""
    return after <= before * (1.0 + rel) + abs_


def alternation(runs: int, order: str) -> list[str]:
    """The sides in run order: ``abab`` → before, after, before, after, ...; ``abba`` → AB BA AB BA ...
    (pairs, each side first in every other pair: a linear drift of the machine cancels over two pairs)."""
    if order not in ("abab", "abba"):
        raise ValueError(f"order must be abab or abba, not {order!r}")
    out: list[str] = []
    for k in range(runs):
        out += ["before", "after"] if order == "abab" or k % 2 == 0 else ["after", "before"]
    return out


def normalised(value: float | None, calib_s: float | None, reference_s: float = CALIB_REFERENCE_S) -> float | None:
    """A rate-like figure (CPU %) scaled to a machine on which the calibration loop takes ``reference_s``: on a
    machine twice as slow the same work shows twice the CPU %, and its loop takes twice as long."""
    if value is None or not calib_s:
        return None
    return value * reference_s / calib_s


def calibration_stats(calibs: Sequence[float | None]) -> dict[str, float | None]:
    """Median, min, max and max/min of one side's calibration times."""
    xs = [c for c in calibs if c is not None]
    if not xs:
        return {"median": None, "min": None, "max": None, "spread": None}
    return {"median": statistics.median(xs), "min": min(xs), "max": max(xs),
            "spread": max(xs) / min(xs) if min(xs) > 0 else None}


@dataclass(frozen=True)
class Row:
    """One line of the verdict table."""

    bench: str
    metric: str
    before: float | None
    after: float | None
    change_pct: float | None
    rule: str
    verdict: str
    unit: str = ""
    note: str = ""


def _complete(before: Sequence[float | None], after: Sequence[float | None]) -> str:
    """'' if every run of both sides has the value, else what is missing."""
    missing = [f"{side} {sum(v is None for v in vals)} of {len(vals)}" for side, vals in
               (("before", before), ("after", after)) if not vals or any(v is None for v in vals)]
    return "" if not missing else "runs without the value: " + ", ".join(missing)


def _judge(missing: str, before: float | None, after: float | None, ok: Callable[[float, float], bool]) -> str:
    if missing or before is None or after is None:
        return INCOMPLETE
    return PASS if ok(before, after) else FAIL


def rise_row(bench: str, metric: str, unit: str, before: Sequence[float | None], after: Sequence[float | None],
             frac: float) -> Row:
    """Median over runs per side; passes when the after median rises by at most ``frac``."""
    b, a = median(before), median(after)
    rule = f"after ≤ before × {1 + frac:.2f}"
    missing = _complete(before, after)
    verdict = _judge(missing, b, a, lambda b, a: rises_at_most(b, a, frac))
    return Row(bench, metric, b, a, change_pct(b, a), rule, verdict, unit, missing)


def no_worse_row(bench: str, metric: str, before: Sequence[float | None], after: Sequence[float | None],
                 rel: float, abs_ms: float) -> Row:
    """Median over runs per side; passes when after ≤ before × (1 + rel) + abs_ms."""
    b, a = median(before), median(after)
    rule = f"after ≤ before × {1 + rel:.2f} + {abs_ms:g} ms"
    missing = _complete(before, after)
    verdict = _judge(missing, b, a, lambda b, a: no_worse(b, a, rel, abs_ms))
    return Row(bench, metric, b, a, change_pct(b, a), rule, verdict, " ms", missing)


def gap_limit_row(bench: str, before: Sequence[float | None], after: Sequence[float | None],
                  limit_s: float = GAP_LIMIT_S) -> Row:
    """Runs with a largest setpoint gap over ``limit_s``, counted per side; passes when the after side has none
    (and every after run has a gap to judge)."""
    nb = sum(1 for g in before if g is not None and g > limit_s)
    na = sum(1 for g in after if g is not None and g > limit_s)
    missing = _complete([0.0] * len(before), after)  # a before run without a gap does not hide an after one
    verdict = INCOMPLETE if missing else (PASS if na == 0 else FAIL)
    note = missing or (f"before: {nb} run(s) over {limit_s:g} s (not held against the change)" if nb else "")
    return Row(bench, f"runs with a gap > {limit_s:g} s", float(nb), float(na), None, "after: none", verdict, "",
               note)


def evaluate_bench(bench: str, before: Sequence[dict[str, float | None]], after: Sequence[dict[str, float | None]],
                   cpu: bool, latency: bool) -> list[Row]:
    """Every rule for one benchmark from the runs' metrics (``gap_s``, ``cpu_pct_total``, ``lat_median_ms``,
    ``lat_p99_ms``, ``calib_s``), plus the calibration (and the normalised CPU) as information."""

    def col(runs: Sequence[dict[str, float | None]], key: str) -> list[float | None]:
        return [r.get(key) for r in runs]

    rows = [rise_row(bench, "largest setpoint gap, median of runs", " s", col(before, "gap_s"), col(after, "gap_s"),
                     GAP_RISE_MAX),
            gap_limit_row(bench, col(before, "gap_s"), col(after, "gap_s"))]
    if cpu:
        rows.append(rise_row(bench, "cpu_pct_total, median of runs", " %", col(before, "cpu_pct_total"),
                             col(after, "cpu_pct_total"), CPU_RISE_MAX))
    else:
        rows.append(Row(bench, "total CPU", None, None, None, "—", NA, "", "this benchmark measures no CPU"))
    if latency:
        rows.append(no_worse_row(bench, "telemetry→setpoint median, median of runs", col(before, "lat_median_ms"),
                                 col(after, "lat_median_ms"), LAT_MEDIAN_REL, LAT_MEDIAN_ABS_MS))
        rows.append(no_worse_row(bench, "telemetry→setpoint p99, median of runs", col(before, "lat_p99_ms"),
                                 col(after, "lat_p99_ms"), LAT_P99_REL, LAT_P99_ABS_MS))
    if any("soak_passed" in r for r in [*before, *after]):
        pb = sum(1 for r in before if r.get("soak_passed"))
        pa = sum(1 for r in after if r.get("soak_passed"))
        rows.append(Row(bench, "runs passing the soak's own checks", float(pb), float(pa), None,
                        "— (memory growth, overruns, gaps: the soak's pass conditions)", INFO, "",
                        f"of {len(before)} / {len(after)}"))
    cb, ca = calibration_stats(col(before, "calib_s")), calibration_stats(col(after, "calib_s"))
    rows.append(Row(bench, "calibration loop wall time, median", cb["median"], ca["median"],
                    change_pct(cb["median"], ca["median"]), "— (the machine's speed)", INFO, " s",
                    f"spread (max/min) before {_fmt(cb['spread'], 2)}, after {_fmt(ca['spread'], 2)}"))
    if cpu:
        nb = [normalised(r.get("cpu_pct_total"), r.get("calib_s")) for r in before]
        na = [normalised(r.get("cpu_pct_total"), r.get("calib_s")) for r in after]
        b, a = median(nb), median(na)
        rows.append(Row(bench, f"cpu_pct_total × {CALIB_REFERENCE_S:g} s / calibration, median", b, a,
                        change_pct(b, a), "— (for comparing days)", INFO, " %"))
    return rows


def accepted(rows: Sequence[Row], runs: int, min_runs: int = MIN_RUNS) -> bool:
    """Every rule passes (or is n/a) and each side had at least ``min_runs`` runs."""
    return runs >= min_runs and bool(rows) and all(r.verdict in OK_VERDICTS for r in rows)


# ---------------------------------------------------------------------------------------------------------------
# the benchmarks' outputs (pure)


def parse_swarm(stdout: str) -> dict[str, Any]:
    """The last JSON object line of ``bench/swarm/run.py --json`` (one run, one size)."""
    for line in reversed(stdout.splitlines()):
        line = line.strip()
        if line.startswith("{"):
            with contextlib.suppress(ValueError):
                d = json.loads(line)
                if isinstance(d, dict):
                    return d
    raise ValueError("no JSON line in the swarm bench's output")


def parse_soak(stdout: str) -> dict[str, Any]:
    """The (indented, multi-line) JSON object of ``bench/soak/run.py --json``."""
    start = stdout.find("{")
    if start < 0:
        raise ValueError("no JSON object in the soak's output")
    d = json.loads(stdout[start:])
    if not isinstance(d, dict):
        raise ValueError("the soak's output is not a JSON object")
    return d


def _num(x: Any) -> float | None:
    return float(x) if isinstance(x, int | float) and not isinstance(x, bool) else None


def metrics_of(kind: str, result: dict[str, Any]) -> dict[str, float | None]:
    """The figures the rules read, from one run's JSON (None where absent)."""
    if kind == "swarm":
        return {"gap_s": _num(result.get("max_setpoint_gap_s")), "cpu_pct_total": _num(result.get("cpu_pct_total")),
                "lat_median_ms": _num(result.get("telemetry_to_setpoint_ms_median")),
                "lat_p99_ms": _num(result.get("telemetry_to_setpoint_ms_p99"))}
    if kind == "soak":
        gap = result.get("max_setpoint_gap_s")
        passed = result.get("passed")
        return {"gap_s": _num(gap.get("max")) if isinstance(gap, dict) else None, "cpu_pct_total": None,
                "lat_median_ms": None, "lat_p99_ms": None,
                "soak_passed": None if not isinstance(passed, bool) else float(passed)}
    raise ValueError(f"unknown benchmark kind {kind!r}")


# ---------------------------------------------------------------------------------------------------------------
# rendering (pure)


def _fmt(x: float | None, digits: int) -> str:
    return "—" if x is None else f"{x:.{digits}f}"


_DIGITS = {" s": 3, " %": 1, " ms": 2, "": 0}


def markdown_table(rows: Sequence[Row]) -> str:
    lines = ["| benchmark | metric | before | after | change | rule | verdict |", "|---|---|---|---|---|---|---|"]
    for r in rows:
        d = _DIGITS.get(r.unit, 3)
        b = "—" if r.before is None else f"{_fmt(r.before, d)}{r.unit}"
        a = "—" if r.after is None else f"{_fmt(r.after, d)}{r.unit}"
        ch = "—" if r.change_pct is None else f"{r.change_pct:+.1f} %"
        verdict = f"**{r.verdict}**" if r.verdict in (FAIL, INCOMPLETE) else r.verdict
        note = f" ({r.note})" if r.note else ""
        lines.append(f"| {r.bench} | {r.metric}{note} | {b} | {a} | {ch} | {r.rule} | {verdict} |")
    return "\n".join(lines)


def runs_table(records: Sequence[dict[str, Any]]) -> str:
    lines = ["| # | benchmark | side | calib wall / CPU s | gap s | cpu % | lat median / p99 ms | note |",
             "|---|---|---|---|---|---|---|---|"]
    for r in records:
        m = r.get("metrics", {})
        lines.append(f"| {r['seq']} | {r['bench']} | {r['side']} | {_fmt(r['calib_wall_s'], 3)} / "
                     f"{_fmt(r['calib_cpu_s'], 3)} | {_fmt(m.get('gap_s'), 3)} | {_fmt(m.get('cpu_pct_total'), 1)} | "
                     f"{_fmt(m.get('lat_median_ms'), 2)} / {_fmt(m.get('lat_p99_ms'), 2)} | "
                     f"{(r.get('error') or '')[:80].replace('|', '/').replace(chr(10), ' ')} |")
    return "\n".join(lines)


def rules_text() -> list[str]:
    return [f"largest setpoint gap (per run; median over runs): after ≤ before × {1 + GAP_RISE_MAX:.2f}, and no "
            f"after-side run over {GAP_LIMIT_S:g} s",
            f"total CPU (cpu_pct_total; median over runs): after ≤ before × {1 + CPU_RISE_MAX:.2f} (soak: n/a)",
            f"telemetry→setpoint latency (median over runs of each run's median / p99): median after ≤ before × "
            f"{1 + LAT_MEDIAN_REL:.2f} + {LAT_MEDIAN_ABS_MS:g} ms, p99 after ≤ before × {1 + LAT_P99_REL:.2f} + "
            f"{LAT_P99_ABS_MS:g} ms",
            f"accepted: every rule passes (n/a and info rows excepted) with ≥ {MIN_RUNS} runs per side"]


# ---------------------------------------------------------------------------------------------------------------
# machine, calibration


def _calibration_loop(n: int) -> int:
    acc = 0
    for i in range(n):
        acc = (acc * 31 + i) & 0xFFFFFFFF
    return acc


def calibrate(iterations: int = CALIB_ITERATIONS) -> tuple[float, float]:
    """(wall s, CPU s) of the fixed pure-Python loop, in this process."""
    w0, c0 = time.perf_counter(), time.process_time()
    _calibration_loop(iterations)
    return time.perf_counter() - w0, time.process_time() - c0


# ---------------------------------------------------------------------------------------------------------------
# the two trees


@dataclass
class Side:
    label: str
    rev: str
    sha: str
    subject: str
    tree: Path
    env: dict[str, str]
    resolved: dict[str, str]


def _git(*args: str) -> str:
    out = subprocess.run(["git", "-C", str(REPO), *args], capture_output=True, text=True, timeout=120, check=False)
    if out.returncode != 0:
        raise SetupError(f"git {' '.join(args)}: {out.stderr.strip()}")
    return out.stdout.strip()


class SetupError(RuntimeError):
    """The comparison cannot start (bad revision, wrong imports, missing script)."""


def side_env(tree: Path, base: dict[str, str]) -> dict[str, str]:
    """The environment of a side's children: its tree first on the path, nothing of the caller's path."""
    drop = {"PYTHONPATH", "PYTHONHOME", "PYTHONSAFEPATH", "COVERAGE_PROCESS_START", "COVERAGE_PROCESS_CONFIG"}
    env = {k: v for k, v in base.items() if k not in drop}
    env["PYTHONPATH"] = str(tree)
    env["OPENBLAS_NUM_THREADS"] = "1"  # as bench/run_all.py runs its benchmarks
    env["COLUMNS"] = "160"
    return env


_PROBE = ("import importlib, json; print(json.dumps({m: importlib.import_module(m).__file__ for m in "
          + repr(PACKAGES) + "}))")


def wrong_imports(resolved: dict[str, str], tree: Path) -> list[str]:
    """The packages (of ``PACKAGES``) that did not resolve inside ``tree``."""
    root = tree.resolve()
    bad = []
    for pkg in PACKAGES:
        path = resolved.get(pkg)
        if not path or not Path(path).resolve().is_relative_to(root):
            bad.append(f"{pkg} -> {path}")
    return bad


def probe(python: str, tree: Path, env: dict[str, str], scratch: Path) -> dict[str, str]:
    """Where the side's packages resolve from, checked three ways (fails with SetupError if any is wrong): a script
    outside the tree run from the tree (as the benches run), ``-c`` from the tree (as ``-m`` children run: the
    working directory first on the path), ``-c`` from elsewhere (PYTHONPATH alone)."""
    script = scratch / "probe_imports.py"
    script.write_text(_PROBE + "\n", encoding="utf-8")
    resolved: dict[str, str] = {}
    for how, argv, cwd in (("script", [python, str(script)], tree), ("-c in tree", [python, "-c", _PROBE], tree),
                           ("-c elsewhere", [python, "-c", _PROBE], scratch)):
        out = subprocess.run(argv, cwd=cwd, env=env, capture_output=True, text=True, timeout=120, check=False)
        if out.returncode != 0:
            raise SetupError(f"import probe ({how}) in {tree} failed: {out.stderr[-1500:]}")
        got = json.loads(out.stdout.strip().splitlines()[-1])
        bad = wrong_imports(got, tree)
        if bad:
            raise SetupError(f"import probe ({how}): with the env given to {tree}'s children these resolve to the "
                             f"wrong tree: {', '.join(bad)}")
        resolved = got
    return resolved


def export(label: str, rev: str, root: Path, python: str, scratch: Path) -> Side:
    sha = _git("rev-parse", "--verify", f"{rev}^{{commit}}")
    subject = _git("log", "-1", "--format=%s", sha)
    tree = root / label
    tree.mkdir(parents=True)
    tar = scratch / f"{label}.tar"
    _git("archive", "--format=tar", "-o", str(tar), sha)
    with tarfile.open(tar) as tf:
        tf.extractall(tree, filter="data")
    tar.unlink()
    # bytecode up front, so neither side's first run pays for compiling
    subprocess.run([python, "-m", "compileall", "-q", str(tree)], capture_output=True, timeout=600, check=False)
    env = side_env(tree, dict(os.environ))
    return Side(label, rev, sha, subject, tree, env, probe(python, tree, env, scratch))


# ---------------------------------------------------------------------------------------------------------------
# running


@dataclass(frozen=True)
class Bench:
    name: str
    kind: str  # "swarm" | "soak"
    script: str
    args: tuple[str, ...]
    timeout_s: float
    latency: bool


def benches(args: argparse.Namespace) -> list[Bench]:
    out = []
    latency_at = {int(s) for s in args.latency_at.split(",") if s.strip()}
    for n in (int(s) for s in args.swarm_sizes.split(",") if s.strip()):
        out.append(Bench(f"swarm-{n}", "swarm", "bench/swarm/run.py",
                         ("--sizes", str(n), "--window", f"{args.swarm_window:g}", "--repeats", "1",
                          "--start-timeout", f"{args.swarm_start_timeout:g}", "--json"),
                         args.swarm_start_timeout + args.swarm_window + 180.0, n in latency_at))
    if not args.no_soak:
        out.append(Bench(f"soak-{args.soak_drones}", "soak", "bench/soak/run.py",
                         ("--drones", str(args.soak_drones), "--duration-s", f"{args.soak_duration_s:g}",
                          "--speed", f"{args.soak_speed:g}", "--json"),
                         args.soak_duration_s / args.soak_speed * 1.5 + 180.0 + 120.0, False))
    return out


def _start_time(pid: int) -> str | None:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[19]
    except (OSError, IndexError):
        return None


def _descendants(pid: int) -> list[tuple[int, str]]:
    """(pid, start time) of every live descendant of ``pid``, from /proc."""
    parent: dict[int, int] = {}
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            with contextlib.suppress(OSError, IndexError, ValueError):
                parent[int(d.name)] = int((d / "stat").read_text().rsplit(")", 1)[1].split()[1])
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        for c in (c for c, pp in parent.items() if pp == p):
            st = _start_time(c)
            if st is not None:
                out.append((c, st))
            todo.append(c)
    return out


def _wait_gone(pid: int, start: str, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if _start_time(pid) != start:
            return True
        time.sleep(0.2)
    return _start_time(pid) != start


def stop_bench(proc: subprocess.Popen[bytes]) -> None:
    """Stop a bench child and whatever it started, by pid: SIGINT to the bench (its ``finally`` stops its sim by
    pid), then SIGKILL; then SIGTERM / SIGKILL to any descendant left over (checked by its start time)."""
    kids = _descendants(proc.pid)
    if proc.poll() is None:
        with contextlib.suppress(ProcessLookupError):
            os.kill(proc.pid, signal.SIGINT)
        try:
            proc.wait(timeout=100)
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                os.kill(proc.pid, signal.SIGKILL)
            with contextlib.suppress(subprocess.TimeoutExpired):
                proc.wait(timeout=10)
    for pid, start in kids:
        if _start_time(pid) == start:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGTERM)
    for pid, start in kids:
        if not _wait_gone(pid, start, 10.0):
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)


def run_one(bench: Bench, side: Side, seq: int, index: int, python: str, work: Path,
            logs: Path | None) -> dict[str, Any]:
    """One run of one benchmark on one side; the calibration right before it, in this process."""
    argv = [python, bench.script, *bench.args]
    soak_dir = work / f"soak-{seq}-{side.label}"
    if bench.kind == "soak":
        argv += ["--out", str(soak_dir)]
    calib_wall, calib_cpu = calibrate()
    rec: dict[str, Any] = {"seq": seq, "bench": bench.name, "side": side.label, "rev": side.rev, "sha": side.sha[:12],
                           "index": index, "calib_wall_s": round(calib_wall, 4), "calib_cpu_s": round(calib_cpu, 4),
                           "calib_iterations": CALIB_ITERATIONS, "load_avg_1m": round(os.getloadavg()[0], 2),
                           "started": time.strftime("%Y-%m-%dT%H:%M:%S"), "argv": argv[1:]}
    err_path = (logs or work) / f"{seq:02d}-{bench.name}-{side.label}.stderr"
    t0 = time.monotonic()
    with err_path.open("wb") as err:
        # its own process group: a Ctrl-C meant for us reaches the bench once, from us, by pid
        proc = subprocess.Popen(argv, cwd=side.tree, env=side.env, stdout=subprocess.PIPE, stderr=err,
                                process_group=0)
        try:
            out_b, _ = proc.communicate(timeout=bench.timeout_s)
            timed_out = False
        except subprocess.TimeoutExpired:
            stop_bench(proc)
            out_b, _ = proc.communicate()
            timed_out = True
        except BaseException:
            stop_bench(proc)
            raise
    out = out_b.decode(errors="replace")
    rec["wall_s"], rec["exit"] = round(time.monotonic() - t0, 1), proc.returncode
    if logs is not None:
        (logs / f"{seq:02d}-{bench.name}-{side.label}.stdout").write_text(out, encoding="utf-8")
        if (soak_dir / "sim.stderr").exists():
            shutil.copy(soak_dir / "sim.stderr", logs / f"{seq:02d}-{bench.name}-{side.label}.sim.stderr")
    shutil.rmtree(soak_dir, ignore_errors=True)
    error = None
    try:
        result = parse_swarm(out) if bench.kind == "swarm" else parse_soak(out)
    except ValueError as exc:
        result, error = {}, str(exc)
    if timed_out:
        error = f"timed out after {bench.timeout_s:g} s"
    elif "error" in result:
        error = str(result["error"])
    if error is not None:
        tail = err_path.read_bytes()[-1500:].decode(errors="replace")
        error = f"{error}; stderr tail: {tail}" if tail.strip() else error
    rec["metrics"] = {**metrics_of(bench.kind, result), "calib_s": rec["calib_wall_s"]}
    rec["error"], rec["result"] = error, result
    return rec


@contextlib.contextmanager
def _sigterm_as_interrupt() -> Iterator[None]:
    def handler(signum: int, frame: FrameType | None) -> None:
        raise KeyboardInterrupt(f"signal {signum}")

    old = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


def compare(args: argparse.Namespace) -> dict[str, Any]:
    python = args.python
    root = Path(tempfile.mkdtemp(prefix="ptzcov-compare-", dir=args.tmp))
    logs = Path(args.out).resolve() / "logs" if args.out else None
    if logs is not None:
        logs.mkdir(parents=True, exist_ok=True)
    scratch = root / "scratch"
    scratch.mkdir()
    records: list[dict[str, Any]] = []
    report: dict[str, Any] = {"machine": run_all.machine(), "started": time.strftime("%Y-%m-%d %H:%M"),
                              "load_avg_1m_at_start": round(os.getloadavg()[0], 2)}
    try:
        sides = {label: export(label, rev, root, python, scratch)
                 for label, rev in (("before", args.before), ("after", args.after))}
        report["sides"] = {k: {"rev": s.rev, "sha": s.sha, "subject": s.subject, "tree": str(s.tree),
                               "resolved": s.resolved} for k, s in sides.items()}
        for label, s in sides.items():
            _log(f"{label}: {s.rev} = {s.sha[:12]} {s.subject[:70]!r}; companion from {s.resolved['companion']}")
        plan = benches(args)
        for b in plan:
            for label, s in sides.items():
                if not (s.tree / b.script).exists():
                    raise SetupError(f"{label} ({s.sha[:12]}) has no {b.script}")
        order = alternation(args.runs, args.order)
        total, seq = len(plan) * len(order), 0
        for b in plan:
            counts = dict.fromkeys(SIDES, 0)
            for label in order:
                seq += 1
                counts[label] += 1
                _log(f"[{seq}/{total}] {b.name} {label} ({sides[label].sha[:8]}) run {counts[label]} ...")
                rec = run_one(b, sides[label], seq, counts[label], python, scratch, logs)
                records.append(rec)
                m = rec["metrics"]
                _log(f"    calib {rec['calib_wall_s']:.3f} s, gap {_fmt(m['gap_s'], 3)} s, cpu "
                     f"{_fmt(m['cpu_pct_total'], 1)} %, latency {_fmt(m['lat_median_ms'], 2)} / "
                     f"{_fmt(m['lat_p99_ms'], 2)} ms, {rec['wall_s']} s" + (f"; ERROR {rec['error'][:300]}"
                                                                              if rec["error"] else ""))
                if args.out:
                    with (Path(args.out) / "runs.jsonl").open("a", encoding="utf-8") as f:
                        f.write(json.dumps(rec) + "\n")
        rows: list[Row] = []
        for b in plan:
            per = {label: [r["metrics"] for r in records if r["bench"] == b.name and r["side"] == label]
                   for label in SIDES}
            rows += evaluate_bench(b.name, per["before"], per["after"], cpu=b.kind == "swarm", latency=b.latency)
        calib = {label: calibration_stats([r["calib_wall_s"] for r in records if r["side"] == label])
                 for label in SIDES}
        report.update(rows=[asdict(r) for r in rows], runs=records, calibration=calib, rules=rules_text(),
                      runs_per_side=args.runs, order=args.order, accepted=accepted(rows, args.runs),
                      benchmarks=[asdict(b) for b in plan])
    finally:
        if args.keep_trees:
            _log(f"trees kept in {root}")
        else:
            shutil.rmtree(root, ignore_errors=True)
    return report


def render_markdown(report: dict[str, Any]) -> str:
    rows = [Row(**r) for r in report["rows"]]
    s = report["sides"]
    verdict = "**accepted**" if report["accepted"] else "**not accepted**"
    cb, ca = report["calibration"]["before"], report["calibration"]["after"]
    lines = [f"# A/B: {s['before']['rev']} ({s['before']['sha'][:12]}) → {s['after']['rev']} "
             f"({s['after']['sha'][:12]})", "",
             f"machine: {report['machine']}", f"measured {report['started']}, load average (1 min) at start "
             f"{report['load_avg_1m_at_start']}; {report['runs_per_side']} runs per side, order "
             f"{report['order']}; calibration ({CALIB_ITERATIONS} iterations of a pure-Python loop, wall s, right "
             f"before each run): median before {_fmt(cb['median'], 3)}, after {_fmt(ca['median'], 3)} "
             f"(all runs {_fmt(min(x for x in (cb['min'], ca['min']) if x is not None), 3)}–"
             f"{_fmt(max(x for x in (cb['max'], ca['max']) if x is not None), 3)})", "",
             markdown_table(rows), "", f"Verdict: {verdict}"
             + ("" if report["runs_per_side"] >= MIN_RUNS else f" (fewer than {MIN_RUNS} runs per side)"), "",
             "Rules:", *(f"- {t}" for t in report["rules"]), "", "Runs:", "", runs_table(report["runs"]), "",
             "Raw runs (one JSON line each):", "", "```jsonl", *(json.dumps(r) for r in report["runs"]), "```"]
    return "\n".join(lines) + "\n"


def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--before", required=True, help="the revision before the change (any git revision)")
    ap.add_argument("--after", default="HEAD", help="the revision after it (default HEAD)")
    ap.add_argument("--runs", type=int, default=MIN_RUNS, help=f"runs per side and benchmark (default {MIN_RUNS})")
    ap.add_argument("--order", choices=("abba", "abab"), default="abba")
    ap.add_argument("--swarm-sizes", default="32,4", help="swarm bench sizes, one benchmark each ('' for none)")
    ap.add_argument("--swarm-window", type=float, default=20.0, help="the swarm bench's --window (wall s)")
    ap.add_argument("--swarm-start-timeout", type=float, default=150.0)
    ap.add_argument("--latency-at", default="4", help="swarm sizes whose latency rules apply (default 4)")
    ap.add_argument("--soak-drones", type=int, default=4)
    ap.add_argument("--soak-duration-s", type=float, default=120.0, help="simulated s (the soak's own default is "
                    "1200)")
    ap.add_argument("--soak-speed", type=float, default=1.0)
    ap.add_argument("--no-soak", action="store_true")
    ap.add_argument("--python", default=sys.executable, help="the interpreter of both sides (default this one)")
    ap.add_argument("--tmp", default=None, help="where the trees are exported (default the system's temp dir)")
    ap.add_argument("--keep-trees", action="store_true")
    ap.add_argument("--out", default=None, help="directory for runs.jsonl, report.md, report.json and the logs")
    ap.add_argument("--json", action="store_true", help="the report as one JSON object on stdout")
    args = ap.parse_args(argv)
    if args.runs < 1:
        ap.error("--runs must be ≥ 1")
    if args.out:
        Path(args.out).mkdir(parents=True, exist_ok=True)
    if not benches(args):
        ap.error("nothing to run: no --swarm-sizes and --no-soak")
    try:
        with _sigterm_as_interrupt():
            report = compare(args)
    except SetupError as exc:
        _log(f"compare: {exc}")
        return 2
    except KeyboardInterrupt:
        _log("compare: interrupted (every run finished so far is in --out's runs.jsonl, if given)")
        return 130
    md = render_markdown(report)
    if args.out:
        (Path(args.out) / "report.md").write_text(md, encoding="utf-8")
        (Path(args.out) / "report.json").write_text(json.dumps(report, indent=1), encoding="utf-8")
    print(json.dumps(report) if args.json else md, end="" if not args.json else "\n", flush=True)
    return 0 if report["accepted"] else 1


if __name__ == "__main__":
    sys.exit(main())
