"""View-angle tracking (eq. 27): wrapping, the law itself, and that the gradient never also drives it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.coverage.controller import controller_step
from companion.coverage.view_angle import AngleReference, tracking_rate_rad_s, wrap_angle_rad
from tests.controller.helpers import ALL, config, state


@pytest.mark.parametrize(
    ("angle", "wrapped"),
    [(0.0, 0.0), (math.pi, math.pi), (-math.pi, math.pi), (3 * math.pi / 2, -math.pi / 2), (7.0, 7.0 - 2 * math.pi)],
)
def test_wrap_into_minus_pi_pi(angle: float, wrapped: float) -> None:
    assert wrap_angle_rad(angle) == pytest.approx(wrapped)


def test_eq27_rate_is_feedforward_plus_gain_times_wrapped_error() -> None:
    ref = AngleReference(math.radians(-170.0), rate_rad_s=0.05)
    # from +170° the short way to −170° is +20°
    rate = tracking_rate_rad_s(math.radians(170.0), ref, 2.0)
    assert rate == pytest.approx(0.05 + 2.0 * math.radians(20.0))


def test_tracked_angle_ignores_the_gradient_even_if_listed_free() -> None:
    target = AngleReference(math.radians(90.0))
    cfg = config(free=ALL, view_angles={"yaw": target}, max_yaw_rate_rad_s=10.0)
    cmd = controller_step(state(yaw_deg=80.0), [], cfg, 0.1)
    assert cmd.yaw_rate_rad_s == pytest.approx(cfg.view_angle_gain_per_s * math.radians(10.0))
    assert cmd.diagnostics.descent[3] == 0.0  # the gradient's yaw component was not used
    assert cmd.diagnostics.gradient[3] != 0.0  # although there was one


def test_tracked_yaw_converges_under_the_rate_limit() -> None:
    cfg = config(free=frozenset({"x", "y", "z", "pan", "tilt"}), view_angles={"yaw": AngleReference(math.pi / 2)})
    s = state(-10, -5, 40)
    chi = s.as_vector()
    for _ in range(150):  # 15 s at 10 Hz
        cmd = controller_step(type(s).from_vector(chi), [], cfg, 0.1)
        assert abs(cmd.yaw_rate_rad_s) <= cfg.limits.max_yaw_rate_rad_s + 1e-12
        chi = chi + cmd.rates() * 0.1
    assert math.degrees(chi[3]) == pytest.approx(90.0, abs=0.5)
    assert np.isfinite(chi).all()
