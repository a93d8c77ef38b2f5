"""docs/sim.md, "Summary JSON", is the ``ptzcov sim --json`` contract: its key table and example are held
against the summaries the code builds (a short kinematic run, and the full run's all-refused summary, which
has every key of a full one). Unit test: no processes."""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import pytest

from companion.coverage.scenario import Scenario
from companion.sim.kinematic import SimSettings, run_kinematic
from companion.sim.summary import summary
from companion.sim.swarm import DroneLive, refused_summary

DOC = Path(__file__).resolve().parents[2] / "docs" / "sim.md"
#: written by the full run only on a mid-run map change (--change-density)
OPTIONAL = {"density_changed_at_s"}


@pytest.fixture(scope="module")
def section() -> str:
    text = DOC.read_text(encoding="utf-8")
    start = text.index("\n## Summary JSON\n")
    end = text.index("\n## ", start + 1)
    return text[start:end]


@pytest.fixture(scope="module")
def kinematic() -> dict[str, Any]:
    sc = Scenario.load("paper-case-1")
    return summary(run_kinematic(sc, SimSettings(duration_s=0.3, rate_hz=10.0), lambda t, a: None))


@pytest.fixture(scope="module")
def full_refused() -> dict[str, Any]:
    sc = Scenario.load("paper-case-1")
    drones = {d.id: DroneLive(d.id, mode="refused", reason="COM_OBL_RC_ACT = 7") for d in sc.drones}
    return refused_summary(sc, drones, Path("run"), "tcp/127.0.0.1:7447", 1.0)


def documented(section: str) -> set[str]:
    """The top-level keys named in the first column of the key table (``drones[]`` -> ``drones``)."""
    names = set()
    for line in section.splitlines():
        if line.startswith("| `"):
            first = line.split(" | ")[0]
            names |= {n.removesuffix("[]") for n in re.findall(r"`([^`]+)`", first) if "." not in n}
    return names


def example(section: str) -> dict[str, Any]:
    block = section.split("```json\n", 1)[1].split("```", 1)[0]
    data: dict[str, Any] = json.loads(block.replace('"ptzcov-runs/…"', '"ptzcov-runs/x"'))
    return data


def test_every_key_is_documented(section: str, kinematic: dict[str, Any], full_refused: dict[str, Any]) -> None:
    assert set(kinematic) <= set(full_refused)
    assert documented(section) == set(full_refused) | OPTIONAL


def test_the_example_is_a_full_summary(section: str, kinematic: dict[str, Any],
                                       full_refused: dict[str, Any]) -> None:
    ex = example(section)
    assert set(ex) == set(full_refused)
    assert ex["mode"] == "full" and kinematic["mode"] == "kinematic"
    drone = ex["drones"][0]
    assert set(drone) == set(kinematic["drones"][0]) | {"state"}  # the full run adds the drone's state
    assert set(drone["final"]) == set(kinematic["drones"][0]["final"])
    assert all(len(row) == 3 for row in ex["coverage_over_time"] + kinematic["coverage_over_time"])


def test_a_refused_drone(section: str, full_refused: dict[str, Any]) -> None:
    entry = full_refused["drones"][0]
    assert set(entry) == {"id", "state", "reason"} and entry["state"] == "refused"
    assert '`{"id", "state": "refused", "reason"}`' in section
