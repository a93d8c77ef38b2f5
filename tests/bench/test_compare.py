"""bench/compare/run.py's pure parts: the statistics, the calibration maths, the verdict rules (issue 20), the
alternation and the parsing of the two benchmarks' outputs, on made-up inputs (no benchmark is run)."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path
from types import ModuleType
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[2]


def _load() -> ModuleType:
    spec = importlib.util.spec_from_file_location("bench_compare_run", ROOT / "bench" / "compare" / "run.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses look their module up
    spec.loader.exec_module(mod)
    return mod


cmp = _load()


def _runs(**cols: list[float | None]) -> list[dict[str, float | None]]:
    n = len(next(iter(cols.values())))
    return [{k: v[i] for k, v in cols.items()} for i in range(n)]


def _row(rows: list[Any], metric_start: str) -> Any:
    return next(r for r in rows if r.metric.startswith(metric_start))


def test_median_skips_missing_values() -> None:
    assert cmp.median([3.0, None, 1.0, 2.0]) == 2.0
    assert cmp.median([4.0, 1.0, 2.0, 3.0]) == 2.5
    assert cmp.median([None, None]) is None
    assert cmp.median([]) is None


def test_change_pct() -> None:
    assert cmp.change_pct(100.0, 105.0) == pytest.approx(5.0)
    assert cmp.change_pct(0.2, 0.18) == pytest.approx(-10.0)
    assert cmp.change_pct(0.0, 1.0) is None
    assert cmp.change_pct(None, 1.0) is None


def test_rises_at_most_is_inclusive() -> None:
    assert cmp.rises_at_most(100.0, 105.0, 0.05)
    assert not cmp.rises_at_most(100.0, 105.01, 0.05)
    assert cmp.rises_at_most(0.2, 0.1, 0.10)


def test_no_worse_allows_relative_and_absolute_noise() -> None:
    # 10 ms × 1.05 + 0.5 ms = 11 ms
    assert cmp.no_worse(10.0, 11.0, 0.05, 0.5)
    assert not cmp.no_worse(10.0, 11.01, 0.05, 0.5)
    # at a tiny latency the absolute allowance dominates
    assert cmp.no_worse(0.1, 0.6, 0.05, 0.5)


@pytest.mark.parametrize(("order", "runs", "expected"), [
    ("abab", 2, ["before", "after", "before", "after"]),
    ("abba", 3, ["before", "after", "after", "before", "before", "after"]),
])
def test_alternation(order: str, runs: int, expected: list[str]) -> None:
    assert cmp.alternation(runs, order) == expected


@pytest.mark.parametrize("order", ["abab", "abba"])
def test_alternation_gives_each_side_its_runs_and_never_three_in_a_row(order: str) -> None:
    seq = cmp.alternation(5, order)
    assert seq.count("before") == seq.count("after") == 5
    assert all(len(set(seq[i:i + 3])) == 2 for i in range(len(seq) - 2))
    with pytest.raises(ValueError):
        cmp.alternation(5, "aabb")


def test_normalised_cpu_scales_with_the_calibration() -> None:
    # the same work on a machine twice as slow: twice the CPU %, twice the loop time, the same normalised figure
    assert cmp.normalised(130.0, 0.2) == pytest.approx(130.0)
    assert cmp.normalised(260.0, 0.4) == pytest.approx(130.0)
    assert cmp.normalised(130.0, 0.1, reference_s=0.2) == pytest.approx(260.0)
    assert cmp.normalised(None, 0.2) is None
    assert cmp.normalised(130.0, None) is None


def test_calibration_stats() -> None:
    st = cmp.calibration_stats([0.21, 0.19, None, 0.38, 0.2])
    assert st["median"] == pytest.approx(0.205)
    assert st["min"] == 0.19 and st["max"] == 0.38
    assert st["spread"] == pytest.approx(2.0)
    assert cmp.calibration_stats([None])["median"] is None


def test_calibrate_times_the_fixed_loop() -> None:
    wall, cpu = cmp.calibrate(20_000)
    assert 0.0 < wall < 5.0 and 0.0 <= cpu < 5.0


BEFORE = _runs(gap_s=[0.16, 0.15, 0.17, 0.16, 0.24], cpu_pct_total=[130.0, 132.0, 128.0, 131.0, 140.0],
               lat_median_ms=[12.0, 12.5, 11.8, 12.2, 13.0], lat_p99_ms=[15.0, 16.0, 14.5, 15.5, 20.0],
               calib_s=[0.2, 0.21, 0.19, 0.2, 0.22])


def test_evaluate_bench_passes_an_equal_or_slightly_noisy_after_side() -> None:
    after = _runs(gap_s=[0.165, 0.16, 0.17, 0.175, 0.15], cpu_pct_total=[133.0, 130.0, 134.0, 131.0, 129.0],
                  lat_median_ms=[12.4, 12.6, 12.0, 12.7, 12.1], lat_p99_ms=[16.0, 15.8, 17.0, 16.5, 15.0],
                  calib_s=[0.2, 0.2, 0.2, 0.2, 0.2])
    rows = cmp.evaluate_bench("swarm-4", BEFORE, after, cpu=True, latency=True)
    assert {r.verdict for r in rows} <= {cmp.PASS, cmp.INFO}
    assert cmp.accepted(rows, runs=5)
    assert not cmp.accepted(rows, runs=3)  # the acceptance asks for ≥ 5 runs per side
    gap = _row(rows, "largest setpoint gap")
    assert gap.before == 0.16 and gap.after == 0.165 and gap.change_pct == pytest.approx(3.125)


def test_gap_median_rising_more_than_10_percent_fails() -> None:
    after = [dict(r, gap_s=g) for r, g in zip(BEFORE, [0.18, 0.18, 0.18, 0.17, 0.19], strict=True)]
    rows = cmp.evaluate_bench("swarm-32", BEFORE, after, cpu=True, latency=False)
    assert _row(rows, "largest setpoint gap").verdict == cmp.FAIL  # 0.18 > 0.16 × 1.1 = 0.176
    assert not cmp.accepted(rows, runs=5)
    ok = [dict(r, gap_s=g) for r, g in zip(BEFORE, [0.176, 0.17, 0.176, 0.17, 0.19], strict=True)]
    assert _row(cmp.evaluate_bench("swarm-32", BEFORE, ok, cpu=True, latency=False),
                "largest setpoint gap").verdict == cmp.PASS


def test_one_after_run_over_half_a_second_fails_even_with_a_good_median() -> None:
    after = [dict(r, gap_s=g) for r, g in zip(BEFORE, [0.15, 0.15, 0.15, 0.15, 0.51], strict=True)]
    rows = cmp.evaluate_bench("soak-4", BEFORE, after, cpu=False, latency=False)
    assert _row(rows, "largest setpoint gap").verdict == cmp.PASS
    limit = _row(rows, "runs with a gap")
    assert limit.verdict == cmp.FAIL and limit.after == 1.0


def test_before_runs_over_half_a_second_are_counted_not_held_against_the_change() -> None:
    before = [dict(r, gap_s=g) for r, g in zip(BEFORE, [0.6, 0.16, 0.16, 0.16, 0.16], strict=True)]
    limit = cmp.gap_limit_row("swarm-32", [r["gap_s"] for r in before], [0.16] * 5)
    assert limit.verdict == cmp.PASS and limit.before == 1.0 and "not held against" in limit.note
    assert cmp.gap_limit_row("x", [0.1], [0.5]).verdict == cmp.PASS  # over, not at


def test_cpu_rule_is_5_percent_on_the_median() -> None:
    # before median 131.0: 137.55 is the most allowed
    after_ok = [dict(r, cpu_pct_total=c) for r, c in zip(BEFORE, [137.5, 137.0, 150.0, 120.0, 137.55], strict=True)]
    after_bad = [dict(r, cpu_pct_total=c) for r, c in zip(BEFORE, [137.6, 138.0, 150.0, 120.0, 137.6], strict=True)]
    assert _row(cmp.evaluate_bench("s", BEFORE, after_ok, cpu=True, latency=False), "cpu_pct_total,").verdict \
        == cmp.PASS
    assert _row(cmp.evaluate_bench("s", BEFORE, after_bad, cpu=True, latency=False), "cpu_pct_total,").verdict \
        == cmp.FAIL


def test_a_benchmark_without_cpu_says_na_and_still_accepts() -> None:
    rows = cmp.evaluate_bench("soak-4", BEFORE, BEFORE, cpu=False, latency=False)
    cpu = _row(rows, "total CPU")
    assert cpu.verdict == cmp.NA and cpu.before is None
    assert not any(r.metric.startswith("cpu_pct_total") for r in rows)
    assert cmp.accepted(rows, runs=5)
    soak = [dict(r, soak_passed=p) for r, p in zip(BEFORE, [1.0, 1.0, 0.0, 1.0, None], strict=True)]
    own = _row(cmp.evaluate_bench("soak-4", soak, soak, cpu=False, latency=False), "runs passing the soak")
    assert own.verdict == cmp.INFO and own.before == own.after == 3.0


def test_latency_rules() -> None:
    # before: median of medians 12.2 ms → allowed 12.2 × 1.05 + 0.5 = 13.31; p99 median 15.5 → 15.5 × 1.1 + 1 = 18.05
    worse_median = [dict(r, lat_median_ms=13.4) for r in BEFORE]
    rows = cmp.evaluate_bench("swarm-4", BEFORE, worse_median, cpu=True, latency=True)
    assert _row(rows, "telemetry→setpoint median").verdict == cmp.FAIL
    assert _row(rows, "telemetry→setpoint p99").verdict == cmp.PASS
    worse_p99 = [dict(r, lat_median_ms=13.3, lat_p99_ms=18.1) for r in BEFORE]
    rows = cmp.evaluate_bench("swarm-4", BEFORE, worse_p99, cpu=True, latency=True)
    assert _row(rows, "telemetry→setpoint median").verdict == cmp.PASS
    assert _row(rows, "telemetry→setpoint p99").verdict == cmp.FAIL
    assert not any("telemetry" in r.metric for r in cmp.evaluate_bench("swarm-32", BEFORE, BEFORE, cpu=True,
                                                                         latency=False))


def test_a_run_without_a_figure_makes_the_rule_incomplete_and_the_change_not_accepted() -> None:
    after = [dict(r) for r in BEFORE]
    after[2]["gap_s"] = None  # e.g. the sim's summary was lost
    rows = cmp.evaluate_bench("swarm-4", BEFORE, after, cpu=True, latency=True)
    assert _row(rows, "largest setpoint gap").verdict == cmp.INCOMPLETE
    assert _row(rows, "runs with a gap").verdict == cmp.INCOMPLETE
    assert "after 1 of 5" in _row(rows, "largest setpoint gap").note
    assert not cmp.accepted(rows, runs=5)


def test_calibration_rows_are_information() -> None:
    before = [dict(r, calib_s=0.2) for r in BEFORE]
    # a machine twice as slow: twice the loop time, twice the CPU % for the same work
    after = [dict(r, calib_s=0.4, cpu_pct_total=2 * float(r["cpu_pct_total"] or 0)) for r in BEFORE]
    rows = cmp.evaluate_bench("swarm-32", before, after, cpu=True, latency=False)
    cal = _row(rows, "calibration loop")
    assert cal.verdict == cmp.INFO and cal.before == 0.2 and cal.after == 0.4
    norm = _row(rows, "cpu_pct_total × 0.2 s")
    assert norm.verdict == cmp.INFO
    assert norm.before == pytest.approx(131.0) and norm.after == pytest.approx(131.0)
    assert _row(rows, "cpu_pct_total,").verdict == cmp.FAIL  # the rule itself is on raw figures


SWARM_LINE = {"drones": 4, "cpu_pct_total": 19.3, "telemetry_to_setpoint_ms_median": 12.4,
              "telemetry_to_setpoint_ms_p99": 15.1, "max_setpoint_gap_s": 0.152, "violations": 0}


def test_parse_swarm_takes_the_last_json_line() -> None:
    out = "some noise\n" + json.dumps({"drones": 2}) + "\n" + json.dumps(SWARM_LINE) + "\n"
    res = cmp.parse_swarm(out)
    assert res == SWARM_LINE
    assert cmp.metrics_of("swarm", res) == {"gap_s": 0.152, "cpu_pct_total": 19.3, "lat_median_ms": 12.4,
                                            "lat_p99_ms": 15.1}
    with pytest.raises(ValueError):
        cmp.parse_swarm("Traceback ...\n")


def test_metrics_of_a_failed_swarm_run_are_missing() -> None:
    assert cmp.metrics_of("swarm", {"drones": 4, "error": "the sim exited"}) == {
        "gap_s": None, "cpu_pct_total": None, "lat_median_ms": None, "lat_p99_ms": None}


def test_parse_soak_reads_the_indented_object() -> None:
    soak = {"drones": 4, "max_setpoint_gap_s": {"median": 0.11, "max": 0.14}, "passed": True, "ok": {}}
    res = cmp.parse_soak(json.dumps(soak, indent=1) + "\n")
    assert res == soak
    assert cmp.metrics_of("soak", res) == {"gap_s": 0.14, "cpu_pct_total": None, "lat_median_ms": None,
                                           "lat_p99_ms": None, "soak_passed": 1.0}
    assert cmp.metrics_of("soak", {"max_setpoint_gap_s": {"median": None, "max": None}})["gap_s"] is None
    with pytest.raises(ValueError):
        cmp.parse_soak("")


def test_wrong_imports_names_a_package_outside_the_tree(tmp_path: Path) -> None:
    tree = tmp_path / "before"
    good = {p: str(tree / p / "__init__.py") for p in cmp.PACKAGES}
    assert cmp.wrong_imports(good, tree) == []
    bad = dict(good, mesh="/work/main/mesh/__init__.py")
    assert cmp.wrong_imports(bad, tree) == ["mesh -> /work/main/mesh/__init__.py"]
    assert cmp.wrong_imports({}, tree) == [f"{p} -> None" for p in cmp.PACKAGES]


def test_side_env_puts_the_tree_on_the_path_and_drops_the_callers() -> None:
    env = cmp.side_env(Path("/tmp/x/after"), {"PYTHONPATH": "/work/main", "HOME": "/h",
                                                "COVERAGE_PROCESS_START": "1"})
    assert env["PYTHONPATH"] == "/tmp/x/after" and env["HOME"] == "/h" and "COVERAGE_PROCESS_START" not in env


def test_markdown_table_marks_failures() -> None:
    rows = [cmp.Row("swarm-4", "m", 1.0, 1.2, 20.0, "after ≤ before × 1.10", cmp.FAIL, " s"),
            cmp.Row("soak-4", "total CPU", None, None, None, "—", cmp.NA)]
    md = cmp.markdown_table(rows)
    assert "| swarm-4 | m | 1.000 s | 1.200 s | +20.0 % | after ≤ before × 1.10 | **FAIL** |" in md
    assert "| soak-4 | total CPU | — | — | — | — | n/a |" in md


def test_render_markdown_of_a_made_up_report() -> None:
    rows = cmp.evaluate_bench("swarm-4", BEFORE, BEFORE, cpu=True, latency=True)
    runs = [{"seq": k + 1, "bench": "swarm-4", "side": side, "calib_wall_s": r["calib_s"], "calib_cpu_s": r["calib_s"],
             "metrics": r, "error": None if k else "timed out | after 10 s"}
            for k, (side, r) in enumerate(zip(cmp.alternation(5, "abba"), BEFORE + BEFORE, strict=True))]
    report = {"machine": "AMD EPYC, 2 cores", "started": "2026-12-17 21:00", "load_avg_1m_at_start": 0.5,
              "sides": {s: {"rev": s, "sha": "0123456789abcdef"} for s in cmp.SIDES}, "rows": [cmp.asdict(r) for r in rows],
              "runs": runs, "calibration": {s: cmp.calibration_stats([r["calib_s"] for r in BEFORE]) for s in cmp.SIDES},
              "rules": cmp.rules_text(), "runs_per_side": 5, "order": "abba", "accepted": cmp.accepted(rows, 5)}
    md = cmp.render_markdown(report)
    assert "Verdict: **accepted**" in md and "machine: AMD EPYC, 2 cores" in md
    assert md.count("\n| 1") >= 1 and "timed out / after 10 s" in md  # a '|' in an error does not break the table
    assert md.count('{"seq"') == 10
