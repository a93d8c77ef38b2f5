"""Collision avoidance: the repulsive potential of eqs. 30–32 and a discrete-time barrier.

The potential v_ij = (min{0, (d² − R²)/(d² − r²)})² acts for r < d < R; its gradient is added to ∂J/∂p_i
with the sign of the proof (docs/errata.md E5: u_p = −ρ(∂J/∂p_i + Σ_j ∂v_ij/∂p_i), repulsive). Distance is 3-D
(the paper) or horizontal (docs/errata.md E8: keeps horizontal separation above r).

The potential alone is a continuous-time argument: a discrete controller with stale neighbour data can
jump across d = r, where v_ij drops to 0 (docs/errata.md E7). The barrier closes that gap: each drone limits its
closing speed towards neighbour j so that

    closing speed × (tick + age of j's data + vehicle response time) ≤ (d̂_ij − r) / 2,

so that two drones doing the same never together close more than the gap before they next react. The
gap uses d̂_ij = d_ij − V_j·age, the distance to j's last known position less how far j may have come
since (V_j its speed bound): with d_ij alone, two drones each seeing the other one tick late close in an
oscillation that overshoots r (g_{k+1} = ¾g_k − ¼g_{k−1}); with d̂_ij each drone's bound is a lower bound
of the true gap and the sum of both closings over a tick stays below it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
DistanceKind = Literal["horizontal", "3d"]

#: the barrier stops all closing this far (m) above r, so two drones halving the gap at once never land on r
BARRIER_GUARD_M = 0.01


@dataclass(frozen=True)
class NeighbourPosition:
    """Where a neighbour was (swarm ENU, m), how old that knowledge is (s), and how fast it can move
    (m/s, in the distance's sense: horizontal, or 3-D) — how far it may have come since."""

    position: FloatArray
    age_s: float = 0.0
    max_speed_m_s: float = 0.0


def separation_vector(own: FloatArray, other: FloatArray, distance: DistanceKind) -> FloatArray:
    """p_i − p_j, with the vertical component dropped for horizontal distance."""
    diff = np.asarray(own, dtype=float) - np.asarray(other, dtype=float)
    if distance == "horizontal":
        diff = diff.copy()
        diff[2] = 0.0
    return diff


def potential(d_m: float, r_m: float, big_r_m: float) -> float:
    """v_ij (eq. 31) as a function of the distance: 0 outside (r, R), → ∞ as d → r⁺."""
    if not r_m < d_m < big_r_m:
        return 0.0
    return float(((d_m**2 - big_r_m**2) / (d_m**2 - r_m**2)) ** 2)


def potential_gradient(
    own: FloatArray, others: Sequence[FloatArray], r_m: float, big_r_m: float, distance: DistanceKind
) -> FloatArray:
    """Σ_j ∂v_ij/∂p_i (eq. 32), per metre, shape (3,). Points away from the neighbours, so −ρ· it repels."""
    grad = np.zeros(3)
    for other in others:
        diff = separation_vector(own, other, distance)
        d2 = float(diff @ diff)
        if r_m**2 < d2 < big_r_m**2:
            grad += 4.0 * (big_r_m**2 - r_m**2) * (d2 - big_r_m**2) / (d2 - r_m**2) ** 3 * diff
    return grad


def pair_distances(states: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Horizontal and 3-D distance (m) of every pair i < j of drones, in the order (0, 1), (0, 2), …, (1, 2), …

    ``states`` holds one state vector per row, its first three entries the position (swarm ENU, m), as
    ``CameraState.as_vector`` writes it. Used by the simulator and by the flight records' replay alike.
    """
    n = len(states)
    idx = [(a, b) for a in range(n) for b in range(a + 1, n)]
    if not idx:
        return np.zeros(0), np.zeros(0)
    a = np.array([p[0] for p in idx])
    b = np.array([p[1] for p in idx])
    diff = states[a, 0:3] - states[b, 0:3]
    return np.hypot(diff[:, 0], diff[:, 1]), np.linalg.norm(diff, axis=1)


def closing_speed_limit_m_s(d_m: float, r_m: float, horizon_s: float) -> float:
    """The largest closing speed (m/s) towards one neighbour: (d − r − guard) / (2 · horizon), 0 once the
    gap is within BARRIER_GUARD_M of r."""
    if horizon_s <= 0:
        raise ValueError(f"the barrier horizon must be positive, got {horizon_s!r}")
    return max(d_m - r_m - BARRIER_GUARD_M, 0.0) / (2.0 * horizon_s)


def apply_barrier(
    velocity_m_s: FloatArray,
    own: FloatArray,
    neighbours: Sequence[NeighbourPosition],
    r_m: float,
    distance: DistanceKind,
    tick_s: float,
    response_time_s: float,
) -> tuple[FloatArray, bool]:
    """The commanded velocity with its closing speed towards every neighbour within the barrier's bound.

    Excess closing speed is first removed along each line of sight (so the drone slides past rather than
    stops); if several constraints still conflict, the velocity is scaled down, which keeps every
    constraint because each allows any non-negative multiple below it. Returns (velocity, changed).
    """
    v = np.asarray(velocity_m_s, dtype=float).copy()
    constraints: list[tuple[FloatArray, float]] = []
    for n in neighbours:
        diff = separation_vector(own, n.position, distance)
        d = float(np.linalg.norm(diff))
        if d < 1e-9:
            # coincident: no direction to keep, allow no motion in the compared plane
            constraints.append((np.zeros(3), 0.0))
            continue
        age = max(n.age_s, 0.0)
        horizon = tick_s + age + max(response_time_s, 0.0)
        d_lower = d - max(n.max_speed_m_s, 0.0) * age
        constraints.append((diff / d, closing_speed_limit_m_s(d_lower, r_m, horizon)))

    def closing(vel: FloatArray, unit: FloatArray) -> float:
        return float(-(vel @ unit))

    changed = False
    for _ in range(3):
        violated = False
        for unit, limit in constraints:
            excess = closing(v, unit) - limit
            if excess > 1e-12:
                v = v + excess * unit
                violated = changed = True
        if not violated:
            break
    scale = 1.0
    for unit, limit in constraints:
        if not np.any(unit):
            # coincident neighbour: only motion along the ignored axis (vertical for horizontal) is safe
            keep = np.zeros(3) if distance == "3d" else np.array([0.0, 0.0, v[2]])
            if np.any(v != keep):
                v, changed = keep, True
            continue
        c = closing(v, unit)
        if c > limit + 1e-12:
            scale = min(scale, limit / c)
    if scale < 1.0:
        v = v * scale
        changed = True
    return v, changed
