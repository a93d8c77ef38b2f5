"""Collision avoidance: eqs. 30–32 (sign per docs/errata.md E5) and the discrete-time barrier with stale data."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from companion.coverage.avoidance import (
    NeighbourPosition,
    apply_barrier,
    potential,
    potential_gradient,
)

R_SMALL, R_BIG = 30.0, 35.0


def test_potential_is_zero_outside_the_band_and_grows_towards_r() -> None:
    assert potential(29.0, R_SMALL, R_BIG) == 0.0
    assert potential(36.0, R_SMALL, R_BIG) == 0.0
    assert potential(30.5, R_SMALL, R_BIG) > potential(33.0, R_SMALL, R_BIG) > 0.0


def test_gradient_matches_finite_differences_and_repels() -> None:
    own, other = np.array([3.0, 31.0, 40.0]), np.array([0.0, 0.0, 45.0])
    grad = potential_gradient(own, [other], R_SMALL, R_BIG, "3d")
    fd = np.zeros(3)
    for k in range(3):
        e = np.zeros(3)
        e[k] = 1e-6
        fd[k] = (potential(float(np.linalg.norm(own + e - other)), R_SMALL, R_BIG)
                 - potential(float(np.linalg.norm(own - e - other)), R_SMALL, R_BIG)) / 2e-6
    np.testing.assert_allclose(grad, fd, rtol=1e-5)
    # the control −ρ·grad points away from the neighbour (docs/errata.md E5: eq. 36 as printed attracts)
    assert float(-grad @ (own - other)) > 0


def test_horizontal_distance_ignores_height() -> None:
    own, other = np.array([0.0, 32.0, 10.0]), np.array([0.0, 0.0, 90.0])
    grad = potential_gradient(own, [other], R_SMALL, R_BIG, "horizontal")
    assert grad[2] == 0.0 and grad[1] < 0
    assert not np.any(potential_gradient(own, [other], R_SMALL, R_BIG, "3d"))  # 3-D: 85 m apart


def test_barrier_removes_only_the_excess_closing_speed() -> None:
    own = np.array([0.0, 0.0, 40.0])
    nbr = NeighbourPosition(np.array([36.0, 0.0, 40.0]), age_s=0.2)
    v, changed = apply_barrier(np.array([5.0, 3.0, 0.0]), own, [nbr], 30.0, "horizontal", 0.1, 0.5)
    horizon = 0.1 + 0.2 + 0.5
    assert changed
    assert v[0] * horizon <= (36.0 - 30.0) / 2 + 1e-9
    assert v[1] == 3.0  # sliding past is allowed
    v2, changed2 = apply_barrier(np.array([-5.0, 0.0, 0.0]), own, [nbr], 30.0, "horizontal", 0.1, 0.5)
    assert not changed2 and v2[0] == -5.0  # moving away is never limited


@settings(max_examples=40, deadline=None)
@given(
    delay_ticks=st.integers(min_value=0, max_value=5),
    speed=st.floats(min_value=1.0, max_value=15.0),
    start_gap=st.floats(min_value=0.5, max_value=30.0),
    lateral=st.floats(min_value=-1.0, max_value=1.0),
    kind=st.sampled_from(["horizontal", "3d"]),
)
def test_two_drones_with_stale_data_never_cross_r(
    delay_ticks: int, speed: float, start_gap: float, lateral: float, kind: str
) -> None:
    """Both drones head straight for each other at full speed; each sees the other delay_ticks late
    (with no response-time allowance, the tightest case)."""
    dt, r = 0.1, 30.0
    p = [np.array([0.0, 0.0, 40.0]), np.array([r + start_gap, lateral * 10, 42.0])]
    history: list[list[np.ndarray]] = [[q.copy() for q in p]]
    for _ in range(300):
        seen = history[max(0, len(history) - 1 - delay_ticks)]
        age = (len(history) - 1 - max(0, len(history) - 1 - delay_ticks)) * dt
        new = []
        for i in (0, 1):
            j = 1 - i
            want = seen[j] - p[i]
            want = speed * want / np.linalg.norm(want)
            nbr = NeighbourPosition(seen[j], age, max_speed_m_s=speed)
            v, _ = apply_barrier(want, p[i], [nbr], r, kind, dt, 0.0)  # type: ignore[arg-type]
            new.append(p[i] + v * dt)
        p = new
        history.append([q.copy() for q in p])
        diff = p[0] - p[1]
        d = float(np.hypot(diff[0], diff[1])) if kind == "horizontal" else float(np.linalg.norm(diff))
        assert d > r


def test_without_the_barrier_one_discrete_step_jumps_across_r() -> None:
    """docs/errata.md E7: the potential alone is zero once d < r, so a step that jumps the band is not resisted."""
    own, other = np.array([0.0, 0.0, 40.0]), np.array([30.3, 0.0, 40.0])
    step = np.array([1.0, 0.0, 0.0])  # 5 m/s for 0.2 s
    assert np.linalg.norm(own + step - other) < R_SMALL
    v, _ = apply_barrier(step / 0.2, own, [NeighbourPosition(other)], R_SMALL, "3d", 0.2, 0.0)
    assert np.linalg.norm(own + v * 0.2 - other) > R_SMALL


def _closest_approach_with_irregular_ticks(plan_over_recent_worst: bool, r: float = 30.0) -> float:
    """Two drones head straight for each other at 8 m/s on fresh data; a loaded machine starves both
    alike, so their ticks come 0.1, 0.1, then 0.6 s apart, over and over (and had been for a while before
    they met: the first stall cannot be foreseen; the response time covers that). Each tick's barrier plans over
    either the interval just ended (what the loop's dt says) or the longest of the last 20 intervals (what
    the companion passes as the command horizon). Returns the closest horizontal approach (m)."""
    pattern = (0.1, 0.1, 0.6)
    p = [np.array([0.0, 0.0, 40.0]), np.array([r + 12.0, 0.0, 40.0])]
    recent: list[float] = list(pattern)
    closest = float("inf")
    for k in range(60):
        horizon = max(recent[-20:]) if plan_over_recent_worst else recent[-1]
        vs = []
        for i in (0, 1):
            want = p[1 - i] - p[i]
            want = 8.0 * want / np.linalg.norm(want)
            v, _ = apply_barrier(want, p[i], [NeighbourPosition(p[1 - i], 0.0, 8.0)], r, "horizontal",
                                 horizon, 0.0)
            vs.append(v)
        interval = pattern[k % 3]
        for _ in range(round(interval / 0.05)):  # the commands stand for the whole interval
            p = [p[0] + vs[0] * 0.05, p[1] + vs[1] * 0.05]
            closest = min(closest, float(np.hypot(*(p[0] - p[1])[:2])))
        recent.append(interval)
    return closest


def test_late_ticks_break_separation_unless_the_barrier_plans_over_the_recent_worst_interval() -> None:
    """Why the companion passes ``max(dt, recent_max_interval_s) + position age`` as the command horizon
    (saturated 32-drone sims came to 13 m of each other with r = 20 m when it passed dt)."""
    assert _closest_approach_with_irregular_ticks(plan_over_recent_worst=False) < 30.0
    assert _closest_approach_with_irregular_ticks(plan_over_recent_worst=True) > 30.0


def test_barrier_with_a_coincident_neighbour_allows_only_motion_along_the_ignored_axis() -> None:
    """No line of sight to a neighbour at the same place: horizontal avoidance keeps only the vertical
    part of the command, 3-D avoidance stops."""
    from companion.coverage.avoidance import NeighbourPosition, apply_barrier

    own = np.array([5.0, 5.0, 30.0])
    here = [NeighbourPosition(np.array([5.0, 5.0, 40.0]))]  # above: coincident horizontally
    v, changed = apply_barrier(np.array([1.0, -2.0, 0.5]), own, here, 10.0, "horizontal", 0.1, 1.0)
    assert changed and v.tolist() == [0.0, 0.0, 0.5]
    same = [NeighbourPosition(own.copy())]
    v, changed = apply_barrier(np.array([1.0, 0.0, 0.5]), own, same, 10.0, "3d", 0.1, 1.0)
    assert changed and not v.any()
    v, changed = apply_barrier(np.zeros(3), own, same, 10.0, "3d", 0.1, 1.0)
    assert not changed and not v.any()  # nothing to take away
