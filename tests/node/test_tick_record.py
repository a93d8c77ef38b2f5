"""The control core (read-back -> command and targets), operator-map parsing, and the flight record."""

from __future__ import annotations

import json
import math
from pathlib import Path
from types import SimpleNamespace

import pytest
from shapely.geometry import Polygon

from companion.coverage.camera import CameraSpec
from companion.node.config import parse_config
from companion.node.tick import ControlCore, MapRefused, ReadBack, parse_operator_map
from companion.record.format import RecordWriter, read_records
from tests.node.helpers import good_config

ORIGIN = (47.397742, 8.545594, 488.0)
SQUARE = ((-200.0, -200.0), (200.0, -200.0), (200.0, 200.0), (-200.0, 200.0))


def _msg(density: dict, region: tuple = SQUARE, version: tuple = (1, 1)) -> SimpleNamespace:
    return SimpleNamespace(version=version, density=density, region=region, baseline=1000.0, gsd_cm=None,
                           aoi_threshold=math.exp(-1), target_coverage=0.95)


GAUSS = {"gaussian": [{"weight": 1.0, "center": [20.0, 40.0], "scale": [20.0, 40.0]}]}


def _core() -> ControlCore:
    cfg = parse_config(good_config(limits={"max_gimbal_rate_deg_s": 30.0}), "d.toml")
    core = ControlCore(cfg, CameraSpec(), frozenset({"x", "y", "z", "yaw", "pan", "tilt", "focal"}), cfg.limits)
    core.set_map(parse_operator_map(_msg(GAUSS), cfg.geofence, ORIGIN))
    return core


def test_map_is_clipped_to_the_geofence() -> None:
    fence = Polygon([(-50, -50), (50, -50), (50, 50), (-50, 50)])
    m = parse_operator_map(_msg(GAUSS), fence, ORIGIN)
    assert m.region.area == pytest.approx(100 * 100)


@pytest.mark.parametrize(
    ("density", "region", "key"),
    [
        ({"gaussian": [{"weight": 1.0, "center": [0, 0], "scale": [0, 1]}]}, SQUARE, "density.gaussian[0].scale"),
        ({"blob": 1}, SQUARE, "density.blob"),
        (GAUSS, ((500.0, 500.0), (600.0, 500.0), (600.0, 600.0)), "region"),
    ],
)
def test_unusable_maps_are_refused_naming_the_field(density: dict, region: tuple, key: str) -> None:
    fence = Polygon([(-220, -220), (220, -220), (220, 220), (-220, 220)])
    with pytest.raises(MapRefused) as err:
        parse_operator_map(_msg(density, region), fence, ORIGIN)
    assert err.value.key == key


def test_step_descends_towards_the_aoi_within_limits() -> None:
    core = _core()
    rb = ReadBack(-60.0, -60.0, 40.0, 0, 0, 0, 0.0, 0.0, 0.0, 8.0)
    out = core.step(rb, [], 0.1)
    vx, vy, _vz = out.command.velocity_enu_m_s
    assert vx > 0 and vy > 0  # towards the density at (20, 40)
    assert math.hypot(vx, vy) <= 5.0 + 1e-9
    assert out.command.focal_rate_mm_s == 0.0  # focal is not free in this config
    assert out.focal_target_mm == 8.0


def test_targets_never_lead_the_readback_by_more_than_half_a_second_of_rate() -> None:
    core = _core()
    rb = ReadBack(-60.0, -60.0, 40.0, 0, 0, 0, 0.0, 0.0, 0.0, 8.0)
    for _ in range(50):  # the gimbal never moves (read-back stays 0): the target must not wind up
        out = core.step(rb, [], 0.1)
    lead = math.radians(30.0) * 0.5
    assert abs(out.pan_target_rad) <= lead + 1e-9 and abs(out.tilt_target_rad) <= lead + 1e-9


def test_published_footprint_is_a_valid_polygon_even_off_the_region() -> None:
    core = _core()
    far = ReadBack(5000.0, 5000.0, 40.0, 0, 0, 0, 0.0, 0.0, 0.0, 8.0).camera_state()
    fp = Polygon(core.footprint(far))
    assert fp.is_valid and fp.area > 0 and fp.distance(Polygon(SQUARE)) > 1000


def test_record_round_trip_skips_torn_lines(tmp_path: Path) -> None:
    path = tmp_path / "r" / "drone-1.jsonl"
    w = RecordWriter(path)
    w.header(drone_id=1)
    w.write("tick", t=0.1, own=[1.0, 2.0, 3.0, 0.0, 0.0, 0.0, 8.0], cost_share=float("nan"))
    w.close()
    with path.open("a") as f:
        f.write('{"type": "tick", "t": 0.2, "own": [1')  # killed mid-write
    recs = list(read_records(path))
    assert [r["type"] for r in recs] == ["header", "tick"]
    assert recs[0]["version"] == 1 and recs[1]["cost_share"] is None
    json.dumps(recs)


def test_the_fence_is_commanded_inside_the_configured_one_by_the_tracking_lag() -> None:
    """A drone the gradient pushes against the fence must not ride past it on the vehicle's lag: the
    controller commands within the fence shrunk by max speed × TRACKING_LAG_S (here 5 m/s × 0.2 s = 1 m)."""
    from companion.node.tick import TRACKING_LAG_S, commanded_fence

    core = _core()
    inset = 5.0 * TRACKING_LAG_S
    fence = core._controller.fence() if core._controller is not None else None
    assert fence is not None and fence.bounds == pytest.approx((-220 + inset, -220 + inset, 220 - inset, 220 - inset))
    # between the commanded and the configured fence, moving out: the command turns it back in
    rb = ReadBack(220.0 - inset / 2, 0.0, 40.0, 2.0, 0.0, 0, 0.0, 0.0, 0.0, 8.0)
    vx, _vy, _vz = core.step(rb, [], 0.1).command.velocity_enu_m_s
    assert vx < 0.0
    # a fence too small to shrink is kept as it is
    sliver = Polygon([(0, 0), (1, 0), (1, 1), (0, 1)])
    assert commanded_fence(sliver, inset).equals(sliver)


def test_the_core_damps_the_position_descent_after_a_reversal_until_a_new_map() -> None:
    """Descents on either side of the density's peak point opposite ways: a reversal, so the next tick's
    position descent is halved (``companion.coverage.damping``); a new map starts a new descent."""
    core = _core()
    west = ReadBack(-60.0, 40.0, 40.0, 0, 0, 0, 0.0, 0.0, 0.0, 8.0)
    east = ReadBack(100.0, 40.0, 40.0, 0, 0, 0, 0.0, 0.0, 0.0, 8.0)
    first = core.step(west, [], 0.1)
    assert first.command.velocity_enu_m_s[0] > 0 and first.position_scale == 1.0
    second = core.step(east, [], 0.1)
    assert second.command.velocity_enu_m_s[0] < 0 and second.position_scale == 1.0
    third = core.step(east, [], 0.1)
    assert third.position_scale == 0.5 and "reversal_damping" in third.command.diagnostics.active_limits
    core.set_map(parse_operator_map(_msg(GAUSS, version=(1, 2)), Polygon(SQUARE), ORIGIN))
    assert core.step(east, [], 0.1).position_scale == 1.0


def test_setpoints_are_redundant_on_a_lossy_link_unless_the_companion_is_starved() -> None:
    from companion.node.app import redundant_setpoints

    assert redundant_setpoints(True, 0.12, 0.1)
    assert not redundant_setpoints(False, 0.12, 0.1)
    assert not redundant_setpoints(True, 0.6, 0.1)  # starved: its gaps are its own; more sends would deepen them
