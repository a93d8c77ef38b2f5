"""Damping of the position descent where it reverses: the coverage cost has kinks.

J is not smooth where two footprints start to overlap: moving a footprint into a neighbour's covers
ground the neighbour already sees, so ∂J/∂p jumps there (for two drones of paper case 1 from about
+1.5·10⁶ to −2.5·10⁶ in one tick). Gradient descent with a saturated speed then flies bang-bang across the
kink, and a vehicle that takes two seconds to reverse from 5 m/s (ArduPilot's default acceleration in the
vehicle model) overshoots by metres each way: a limit cycle with the footprints touching and parting
every few seconds, coverage stuck below its optimum (seen in ``ptzcov sim`` of case 1 with ArduPilot).

``ReversalDamping`` scales the position part of the descent by ½ for every reversal of its direction
(an angle over 120° between one tick's descent and the next) in the last ``window_s`` seconds, down to
``floor``. Near a kink the reversals keep coming and the drone settles at the kink at a crawl; once it
has gone ``window_s`` without one, the full gain is back. The scale multiplies the descent *before* the
box limits, saturation, geofence and barrier, so those hold as before. Pure: no clock, no I/O.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field

#: the descent turned by more than this between two ticks counts as a reversal
REVERSAL_COS = math.cos(math.radians(120.0))


@dataclass
class ReversalDamping:
    """The position-descent scale (``scale``, in [floor, 1]) from the reversals seen so far.

    ``update(descent_xyz, dt_s)`` takes one tick's position descent (m/s, before limits) and the tick's
    length (s) and returns the scale for the next tick.
    """

    window_s: float = 10.0
    floor: float = 1.0 / 16.0
    scale: float = 1.0
    _now_s: float = 0.0
    _previous: tuple[float, float, float, float] | None = None  # the last non-zero descent and its norm
    _reversals: deque[float] = field(default_factory=deque)  # times (s) of the reversals in the window

    def update(self, descent_xyz: Sequence[float], dt_s: float) -> float:
        self._now_s += max(dt_s, 0.0)
        x, y, z = (float(descent_xyz[0]), float(descent_xyz[1]), float(descent_xyz[2]))
        norm = math.sqrt(x * x + y * y + z * z)
        if norm > 0.0 and math.isfinite(norm):
            if self._previous is not None:
                px, py, pz, pn = self._previous
                if (x * px + y * py + z * pz) < REVERSAL_COS * norm * pn:
                    self._reversals.append(self._now_s)
            self._previous = (x, y, z, norm)
        while self._reversals and self._reversals[0] <= self._now_s - self.window_s:
            self._reversals.popleft()
        self.scale = max(self.floor, 0.5 ** len(self._reversals))
        return self.scale
