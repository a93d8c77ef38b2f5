"""Branch coverage per package from coverage.py JSON reports, side by side.

    python -m tests.harness.coverage_by_package BEFORE.json [AFTER.json]

A report comes from ``pytest --cov=companion --cov=mesh --cov=sitl_mock --cov=gimbal --cov-branch
--cov-report=json:FILE``. With two reports it prints the change and exits 1 if any package's branch
coverage dropped (by more than 0.05 points, the rounding of one branch in the largest package)."""

from __future__ import annotations

import json
import sys
from collections.abc import Sequence
from pathlib import Path

PACKAGES = ("companion/coverage", "companion/node", "companion/vehicle", "companion/operator", "companion/sim",
            "companion/record", "companion", "gimbal", "mesh", "sitl_mock")


def package_of(path: str) -> str | None:
    """The first package (most specific first) whose folder holds ``path``; ``companion`` alone is its
    top-level modules (cli.py, sim_cli.py, eval_cli.py)."""
    for p in PACKAGES:
        if path.startswith(p + "/"):
            return p
    return None


def by_package(report: Path) -> dict[str, tuple[int, int]]:
    """Package -> (covered branches, branches)."""
    out = {p: (0, 0) for p in PACKAGES}
    for path, f in json.loads(report.read_text())["files"].items():
        p = package_of(path)
        if p is not None:
            s = f["summary"]
            cov, n = out[p]
            out[p] = (cov + s["covered_branches"], n + s["num_branches"])
    return out


def pct(c: tuple[int, int]) -> float:
    return 100.0 * c[0] / c[1] if c[1] else 100.0


def main(argv: Sequence[str]) -> int:
    reports = [by_package(Path(a)) for a in argv]
    if len(reports) == 1:
        print(f"{'package':<20} {'branches':>14} {'%':>7}")
        for p, c in reports[0].items():
            print(f"{p:<20} {c[0]:>6}/{c[1]:<7} {pct(c):>6.2f}")
        return 0
    before, after = reports
    print(f"{'package':<20} {'before':>22} {'after':>22} {'change':>8}")
    dropped = []
    for p in PACKAGES:
        b, a = before[p], after[p]
        d = pct(a) - pct(b)
        flag = "  DROP" if d < -0.05 else ""
        if flag:
            dropped.append(p)
        print(f"{p:<20} {b[0]:>6}/{b[1]:<6} {pct(b):>7.2f} % {a[0]:>6}/{a[1]:<6} {pct(a):>7.2f} % {d:>+7.2f}{flag}")
    return 1 if dropped else 0


if __name__ == "__main__":
    if len(sys.argv) not in (2, 3):
        sys.exit(__doc__)
    sys.exit(main(sys.argv[1:]))
