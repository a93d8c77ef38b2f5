"""controller_step: descent, scaling, neighbours, the barrier inside the controller."""

from __future__ import annotations

import numpy as np
import pytest

from companion.coverage.camera import CameraSpec
from companion.coverage.config import Avoidance
from companion.coverage.controller import Neighbour, controller_step, footprint_scales
from companion.coverage.cost import Camera
from tests.controller.helpers import ALL, PROBLEM, config, state


def _cost(states: dict[int, object]) -> float:
    return PROBLEM.cost({k: Camera(CameraSpec(), s) for k, s in states.items()})  # type: ignore[arg-type]


@pytest.mark.parametrize("free", [frozenset({"x", "y", "z"}), ALL, frozenset({"pan", "tilt", "focal"})])
def test_a_small_step_along_the_command_lowers_j(free: frozenset[str]) -> None:
    own, other = state(-10, -5, 40, yaw_deg=10), state(10, 5, 45, pan_deg=5)
    cmd = controller_step(own, [Neighbour(2, other)], config(free=free), 0.1)
    moved = type(own).from_vector(own.as_vector() + 0.01 * cmd.rates())
    assert _cost({1: moved, 2: other}) < _cost({1: own, 2: other})


def test_command_is_a_pure_function() -> None:
    own, nbr = state(-10, -5, 40), Neighbour(2, state(10, 5, 45), age_s=0.3)
    a = controller_step(own, [nbr], config(), 0.1)
    b = controller_step(own, [nbr], config(), 0.1)
    np.testing.assert_array_equal(a.rates(), b.rates())


def test_scaling_follows_errata() -> None:
    s = state(z=50.0, focal_mm=5.0)
    h = footprint_scales(s, CameraSpec())
    corner = np.hypot(2.5, 1.5) / 5.0  # tan of the corner ray's off-nadir angle at nadir
    h_angle = 50.0 * (1 + corner**2)  # z / cos²θ
    np.testing.assert_allclose(h, [1, 1, 1, h_angle, h_angle, h_angle, 50 * 4.0 / (2 * 25.0)])
    tilted = footprint_scales(state(z=50.0, focal_mm=5.0, tilt_deg=50.0), CameraSpec())
    assert tilted[5] > 5 * h_angle  # a tilted camera's far edge moves much faster per radian


def test_footprint_motion_is_capped_per_tick() -> None:
    from dataclasses import replace

    cfg = config(max_speed_m_s=1e3, max_climb_m_s=1e3, max_yaw_rate_rad_s=1e3, max_gimbal_rate_rad_s=1e3,
                 max_zoom_rate_mm_s=1e3)
    cfg = replace(cfg, gains=replace(cfg.gains, rho=100.0))
    s = state(-10, 0, 40)
    cmd = controller_step(s, [], cfg, 0.1)
    motion = np.linalg.norm(cmd.rates() * 0.1 * footprint_scales(s, CameraSpec()))
    assert motion == pytest.approx(cfg.gains.max_footprint_step_m, rel=1e-6)
    assert "footprint_step" in cmd.diagnostics.active_limits


def test_only_overlapping_footprints_enter_the_gradient() -> None:
    far = Neighbour(2, state(150, 150, 40))
    near = Neighbour(3, state(5, 0, 40))
    cmd = controller_step(state(0, 0, 40), [far, near], config(), 0.1)
    assert cmd.diagnostics.coverage_neighbours == (3,)


def test_a_neighbour_with_an_empty_footprint_never_counts_for_coverage() -> None:
    """An empty footprint marks a neighbour known only for avoidance: even overlapping, it is left out,
    and the gradient is the one without it."""
    from shapely.geometry import Polygon

    near = Neighbour(3, state(5, 0, 40))
    alone = controller_step(state(0, 0, 40), [], config(), 0.1)
    excluded = controller_step(state(0, 0, 40), [Neighbour(3, state(5, 0, 40), footprint=Polygon())], config(), 0.1)
    shared = controller_step(state(0, 0, 40), [near], config(), 0.1)
    assert excluded.diagnostics.coverage_neighbours == ()
    np.testing.assert_array_equal(excluded.diagnostics.gradient, alone.diagnostics.gradient)
    assert shared.diagnostics.coverage_neighbours == (3,)
    assert not np.allclose(shared.diagnostics.gradient, alone.diagnostics.gradient)


def test_barrier_inside_the_controller_with_stale_neighbour() -> None:
    """The density pulls drone 1 towards the neighbour; the commanded closing speed obeys the bound."""
    av = Avoidance(30.0, 35.0, "horizontal")
    cfg = config(free=frozenset({"x", "y"}), avoidance=av)
    own = state(0, -10, 40)
    nbr = Neighbour(2, state(0, 22, 60), age_s=0.4)
    cmd = controller_step(own, [nbr], cfg, 0.1)
    assert "barrier" in cmd.diagnostics.active_limits
    unit = np.array([0.0, -1.0])  # from the neighbour to us
    closing = -float(np.dot(cmd.velocity_enu_m_s[:2], unit))
    gap = 32.0 - cfg.limits.max_speed_m_s * 0.4 - 30.0
    assert closing * (0.1 + 0.4 + cfg.gains.response_time_s) <= max(gap, 0.0) / 2 + 1e-9


@pytest.mark.parametrize("horizon_s", [0.6, 1.5])
def test_a_longer_command_horizon_keeps_the_barrier_over_it(horizon_s: float) -> None:
    """A tick that may stand longer than dt (late ticks, old telemetry) closes in more slowly: the bound
    holds over the horizon, not over dt."""
    av = Avoidance(30.0, 35.0, "horizontal")
    cfg = config(free=frozenset({"x", "y"}), avoidance=av)
    own, nbr = state(0, -10, 40), Neighbour(2, state(0, 22, 60), age_s=0.1)
    unit = np.array([0.0, -1.0])
    on_dt = -float(np.dot(controller_step(own, [nbr], cfg, 0.1).velocity_enu_m_s[:2], unit))
    cmd = controller_step(own, [nbr], cfg, 0.1, command_horizon_s=horizon_s)
    closing = -float(np.dot(cmd.velocity_enu_m_s[:2], unit))
    gap = 32.0 - cfg.limits.max_speed_m_s * 0.1 - 30.0
    assert 0 < closing < on_dt
    assert closing * (horizon_s + 0.1 + cfg.gains.response_time_s) <= gap / 2 + 1e-9
    with pytest.raises(ValueError, match="horizon"):
        controller_step(own, [nbr], cfg, 0.1, command_horizon_s=float("inf"))
