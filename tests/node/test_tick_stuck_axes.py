"""Stuck-gimbal detection in the control core (``companion.node.tick``: ``AxisWatch``, ``ControlCore``)."""

from __future__ import annotations

import math

from companion.coverage.camera import CameraSpec
from companion.node.config import parse_config
from companion.node.tick import STUCK_AFTER_S, AxisWatch, ControlCore, ReadBack, parse_operator_map
from tests.node.fakes import MAP, ORIGIN
from tests.node.helpers import good_config


def test_axis_watch_flags_an_axis_that_does_not_follow_and_never_one_that_does() -> None:
    stuck, follows = AxisWatch(), AxisWatch()
    flagged: list[bool] = []
    for k in range(int(STUCK_AFTER_S / 0.1) + 3):
        target = 0.1 + 0.01 * k
        flagged.append(stuck.update(target, 0.0, 0.1))
        assert not follows.update(target, target - 0.02, 0.1)  # lags 1.1°, but moves
    assert flagged[-1] and not any(flagged[: int(STUCK_AFTER_S / 0.1)])


def test_core_drops_a_stuck_gimbal_axis_and_keeps_covering_with_the_rest() -> None:
    cfg = parse_config(good_config(drone={"id": 1, "free": ["x", "y", "z", "pan", "tilt"]}), "d.toml")
    core = ControlCore(cfg, CameraSpec(), frozenset({"x", "y", "z", "yaw", "pan", "tilt"}), cfg.limits)
    core.set_map(parse_operator_map(MAP, cfg.geofence, ORIGIN))
    rb = ReadBack(0.0, 10.0, 40.0, 0, 0, 0, 0.0, 0.0, 0.0, 8.0)  # over the density's edge; the gimbal never moves
    core.reset_targets(rb)
    newly: list[str] = []
    for _ in range(40):
        out = core.step(rb, [], 0.1)
        newly += out.newly_stuck
    assert newly and set(newly) <= {"pan", "tilt"} and core.stuck == frozenset(newly)
    assert core.free == frozenset({"x", "y", "z", "pan", "tilt"}) - core.stuck
    out = core.step(rb, [], 0.1)
    rates = out.command.rates()
    assert all(rates[k] == 0.0 for k, n in ((4, "pan"), (5, "tilt")) if n in core.stuck)
    assert math.hypot(rates[0], rates[1]) > 0.1  # still flying towards the density
