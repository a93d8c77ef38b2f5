"""Coverage rates: the paper's |AOI ∩ ∪B_i| / |AOI| and the density-weighted ∫_{∪B_i ∩ Q} φ / ∫_Q φ."""

from __future__ import annotations

from collections.abc import Iterable

import shapely
from shapely.geometry import Polygon
from shapely.geometry.base import BaseGeometry


def area_coverage(area_of_interest: BaseGeometry, footprints: Iterable[Polygon]) -> float:
    """Fraction of the area of interest inside at least one footprint (0 when the AOI is empty)."""
    if area_of_interest.is_empty or area_of_interest.area <= 0:
        return 0.0
    union = shapely.union_all([f for f in footprints if not f.is_empty])
    if union.is_empty:
        return 0.0
    return float(area_of_interest.intersection(union).area / area_of_interest.area)
