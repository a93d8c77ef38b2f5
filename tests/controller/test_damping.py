"""``ReversalDamping``: the position descent is halved per reversal in the last window, and only then."""

from __future__ import annotations

import math

import pytest

from companion.coverage.controller import controller_step
from companion.coverage.damping import ReversalDamping
from tests.controller.helpers import config, state


def test_a_steady_descent_keeps_the_full_gain() -> None:
    d = ReversalDamping()
    for k in range(200):  # turning slowly (a curve) is not a reversal
        a = 0.01 * k
        assert d.update((math.cos(a), math.sin(a), 0.1), 0.1) == 1.0


def test_each_reversal_halves_the_gain_down_to_the_floor_and_a_quiet_window_restores_it() -> None:
    d = ReversalDamping(window_s=10.0, floor=1 / 16)
    d.update((0.0, 5.0, 0.0), 0.1)
    scales = [d.update((0.0, 5.0 * (-1) ** k, 0.0), 0.1) for k in range(1, 7)]
    assert scales == [0.5, 0.25, 0.125, 0.0625, 0.0625, 0.0625]
    for _ in range(99):  # 9.9 s more in one direction: the reversals are still in the window
        assert d.update((0.0, 1.0, 0.0), 0.1) < 1.0
    for _ in range(10):
        last = d.update((0.0, 1.0, 0.0), 0.1)
    assert last == 1.0


def test_a_turn_of_less_than_120_degrees_is_not_a_reversal() -> None:
    d = ReversalDamping()
    d.update((1.0, 0.0, 0.0), 0.1)
    assert d.update((math.cos(math.radians(115)), math.sin(math.radians(115)), 0.0), 0.1) == 1.0
    assert d.update((math.cos(math.radians(240)), math.sin(math.radians(240)), 0.0), 0.1) == 0.5  # 125°


def test_a_zero_or_non_finite_descent_neither_counts_nor_breaks_the_comparison() -> None:
    d = ReversalDamping()
    d.update((1.0, 0.0, 0.0), 0.1)
    assert d.update((0.0, 0.0, 0.0), 0.1) == 1.0
    assert d.update((math.nan, 0.0, 0.0), 0.1) == 1.0
    assert d.update((-1.0, 0.0, 0.0), 0.1) == 0.5  # compared with the last real direction


def test_the_controller_scales_only_the_position_descent_and_refuses_a_bad_scale() -> None:
    cfg, own = config(), state(-10, -5, 40, yaw_deg=10)
    full = controller_step(own, [], cfg, 0.1)
    half = controller_step(own, [], cfg, 0.1, position_scale=0.5)
    assert half.diagnostics.descent[0:3] == pytest.approx(0.5 * full.diagnostics.descent[0:3])
    assert half.diagnostics.descent[3:] == pytest.approx(full.diagnostics.descent[3:])
    assert "reversal_damping" in half.diagnostics.active_limits
    for bad in (0.0, 1.5, math.nan):
        with pytest.raises(ValueError, match="position scale"):
            controller_step(own, [], cfg, 0.1, position_scale=bad)
