"""Density maps φ(q) over the swarm frame: Gaussian mixtures, weighted polygons, rasters.

Each map knows how to split itself into convex *pieces* on which it is smooth (the cost integrals are
computed piece by piece, so a piecewise-constant map is integrated exactly at its edges), its length
scale (how finely quadrature must resolve it), and its area of interest {q ∈ Q : φ(q) ≥ threshold}.
Files are read by ``density_files``; this module is pure.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np
import shapely
from numpy.typing import NDArray
from shapely.geometry import Polygon, box
from shapely.geometry.base import BaseGeometry

from companion.coverage.geometry import convex_pieces

FloatArray = NDArray[np.float64]
Evaluator = Callable[[FloatArray], FloatArray]

#: up to this many points a Gaussian mixture evaluates all its terms in one (terms, points) array
_BROADCAST_POINTS = 1 << 16


@dataclass(frozen=True)
class DensityPiece:
    """A convex polygon on which φ is given by ``evaluate`` (smooth there)."""

    polygon: Polygon
    evaluate: Evaluator


class DensityMap(ABC):
    """φ: swarm-frame points (N, 2) in metres -> non-negative weights (N,)."""

    @abstractmethod
    def value(self, points: FloatArray) -> FloatArray:
        """φ at each point."""

    @abstractmethod
    def pieces(self, region: Polygon) -> list[DensityPiece]:
        """Convex pieces covering region ∩ support(φ), φ smooth on each."""

    @property
    @abstractmethod
    def length_scale_m(self) -> float:
        """The shortest distance over which φ changes appreciably (for quadrature), metres."""

    @abstractmethod
    def area_of_interest(self, region: Polygon, threshold: float) -> BaseGeometry:
        """{q ∈ region : φ(q) ≥ threshold} as a polygonal geometry."""

    @abstractmethod
    def to_dict(self) -> dict[str, Any]:
        """A JSON-able description in the density file format (docs/density.md)."""


@dataclass(frozen=True)
class GaussianTerm:
    """weight · exp(−((x − cx)/sx)² − ((y − cy)/sy)²); centre and scale in metres."""

    weight: float
    center: tuple[float, float]
    scale: tuple[float, float]


@dataclass(frozen=True)
class GaussianMixture(DensityMap):
    """φ(q) = Σ weight·exp(−((x−cx)/sx)² − ((y−cy)/sy)²) (the scenario file's ``[[density.gaussian]]``)."""

    terms: tuple[GaussianTerm, ...]
    #: grid spacing (m) used to trace the area of interest's boundary; the area error is ~(spacing/scale)²
    contour_spacing_m: float = field(default=0.25, compare=False)

    def value(self, points: FloatArray) -> FloatArray:
        x, y = points[..., 0], points[..., 1]
        if x.size <= _BROADCAST_POINTS and self.terms:
            # all terms at once, (terms, points): a fixed ~10 numpy calls per evaluation instead of ~11 per
            # term (the cost's quadrature calls this on a few thousand points per tick); the same values
            return self._terms_array(x.reshape(-1), y.reshape(-1)).sum(axis=0).reshape(x.shape)
        total = np.zeros(np.shape(x))
        for t in self.terms:
            total = total + t.weight * np.exp(
                -(((x - t.center[0]) / t.scale[0]) ** 2) - ((y - t.center[1]) / t.scale[1]) ** 2
            )
        return total

    @cached_property
    def _term_columns(self) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
        """Centres, scales and weights as (terms, 1) columns."""
        cols = np.array([[t.center[0], t.center[1], t.scale[0], t.scale[1], t.weight] for t in self.terms]).T
        cx, cy, sx, sy, weight = (c[:, None].copy() for c in cols)
        return cx, cy, sx, sy, weight

    def _terms_array(self, x: FloatArray, y: FloatArray) -> FloatArray:
        """weight · exp(−((x−cx)/sx)² − ((y−cy)/sy)²) per term (rows) and point, in place where possible."""
        cx, cy, sx, sy, weight = self._term_columns
        u = x - cx
        u /= sx
        u *= u
        v = y - cy
        v /= sy
        v *= v
        np.negative(u, out=u)
        u -= v
        np.exp(u, out=u)
        u *= weight
        return u

    def pieces(self, region: Polygon) -> list[DensityPiece]:
        return [DensityPiece(p, self.value) for p in convex_pieces(region)]

    @property
    def length_scale_m(self) -> float:
        return min(min(t.scale) for t in self.terms)

    def area_of_interest(self, region: Polygon, threshold: float) -> BaseGeometry:
        return _contour_region(self.value, region, threshold, self.contour_spacing_m)

    def to_dict(self) -> dict[str, Any]:
        return {
            "gaussian": [
                {"weight": t.weight, "center": list(t.center), "scale": list(t.scale)} for t in self.terms
            ]
        }


@dataclass(frozen=True)
class WeightedPolygon:
    """A polygon (swarm frame, metres) of constant weight."""

    polygon: Polygon
    weight: float


class PolygonDensity(DensityMap):
    """φ(q) = Σ weights of the polygons containing q (overlapping polygons add)."""

    def __init__(self, polygons: Sequence[WeightedPolygon]) -> None:
        self.polygons = tuple(polygons)

    def value(self, points: FloatArray) -> FloatArray:
        pts = shapely.points(points[..., 0], points[..., 1])
        total = np.zeros(np.shape(points)[:-1])
        for wp in self.polygons:
            total = total + wp.weight * shapely.covers(wp.polygon, pts)
        return total

    def pieces(self, region: Polygon) -> list[DensityPiece]:
        out: list[DensityPiece] = []
        for wp in self.polygons:
            part = wp.polygon.intersection(region)
            for poly in shapely.get_parts(part):
                if isinstance(poly, Polygon):
                    out.extend(DensityPiece(p, _constant(wp.weight)) for p in convex_pieces(poly))
        return out

    @property
    def length_scale_m(self) -> float:
        return math.inf  # constant on each piece

    def area_of_interest(self, region: Polygon, threshold: float) -> BaseGeometry:
        return _piecewise_constant_aoi([(wp.polygon, wp.weight) for wp in self.polygons], region, threshold)

    def to_dict(self) -> dict[str, Any]:
        # always the swarm-frame form (GeoJSON is converted once, where the origin is known)
        items: list[dict[str, Any]] = []
        for wp in self.polygons:
            item: dict[str, Any] = {
                "weight": wp.weight,
                "polygon": [[float(x), float(y)] for x, y in wp.polygon.exterior.coords[:-1]],
            }
            if wp.polygon.interiors:
                item["holes"] = [[[float(x), float(y)] for x, y in r.coords[:-1]] for r in wp.polygon.interiors]
            items.append(item)
        return {"polygon": items}


class RasterDensity(DensityMap):
    """A grid of constant cells. ``values[row, col]``, row 0 at the *north* edge (image order);
    ``bounds`` = (x_min, y_min, x_max, y_max) in metres, swarm frame."""

    def __init__(self, values: FloatArray, bounds: tuple[float, float, float, float]) -> None:
        self.values = np.asarray(values, dtype=float)
        self.bounds = bounds

    @cached_property
    def _cells(self) -> list[tuple[Polygon, float]]:
        rows, cols = self.values.shape
        x0, y0, x1, y1 = self.bounds
        dx, dy = (x1 - x0) / cols, (y1 - y0) / rows
        out = []
        for r in range(rows):
            for c in range(cols):
                v = float(self.values[r, c])
                if v > 0:
                    top = y1 - r * dy
                    out.append((box(x0 + c * dx, top - dy, x0 + (c + 1) * dx, top), v))
        return out

    def value(self, points: FloatArray) -> FloatArray:
        rows, cols = self.values.shape
        x0, y0, x1, y1 = self.bounds
        x, y = points[..., 0], points[..., 1]
        c = np.floor((x - x0) / (x1 - x0) * cols).astype(int)
        r = np.floor((y1 - y) / (y1 - y0) * rows).astype(int)
        inside = (c >= 0) & (c < cols) & (r >= 0) & (r < rows)
        out = np.zeros(np.shape(x))
        out[inside] = self.values[r[inside], c[inside]]
        return out

    def pieces(self, region: Polygon) -> list[DensityPiece]:
        out: list[DensityPiece] = []
        for cell, v in self._cells:
            part = cell.intersection(region)
            for poly in shapely.get_parts(part):
                if isinstance(poly, Polygon) and poly.area > 0:
                    out.extend(DensityPiece(p, _constant(v)) for p in convex_pieces(poly))
        return out

    @property
    def length_scale_m(self) -> float:
        return math.inf

    def area_of_interest(self, region: Polygon, threshold: float) -> BaseGeometry:
        return shapely.union_all([c for c, v in self._cells if v >= threshold]).intersection(region)

    def to_dict(self) -> dict[str, Any]:
        return {"raster": {"values": self.values.tolist(), "bounds": [float(b) for b in self.bounds]}}


def _constant(weight: float) -> Evaluator:
    def evaluate(points: FloatArray) -> FloatArray:
        return np.full(np.shape(points)[:-1], weight)

    return evaluate


def _piecewise_constant_aoi(
    parts: list[tuple[Polygon, float]], region: Polygon, threshold: float
) -> BaseGeometry:
    """Faces of the polygons' overlay whose summed weight reaches the threshold."""
    boundaries = shapely.union_all([p.boundary for p, _ in parts] + [region.boundary])
    faces = [f for f in shapely.get_parts(shapely.polygonize([boundaries])) if f.area > 0]
    keep = []
    for face in faces:
        probe = face.representative_point()
        if not region.covers(probe):
            continue
        if sum(w for p, w in parts if p.covers(probe)) >= threshold:
            keep.append(face)
    return shapely.union_all(keep) if keep else Polygon()


def _contour_region(value: Evaluator, region: Polygon, threshold: float, spacing_m: float) -> BaseGeometry:
    """{φ ≥ threshold} ∩ region traced by marching squares on a grid (contourpy)."""
    import contourpy

    x0, y0, x1, y1 = region.bounds
    nx = max(16, min(4000, math.ceil((x1 - x0) / spacing_m) + 1))
    ny = max(16, min(4000, math.ceil((y1 - y0) / spacing_m) + 1))
    xs, ys = np.linspace(x0, x1, nx), np.linspace(y0, y1, ny)
    gx, gy = np.meshgrid(xs, ys)
    z = value(np.stack([gx, gy], axis=-1))
    gen = contourpy.contour_generator(
        xs, ys, z, fill_type=contourpy.FillType.OuterOffset, line_type=contourpy.LineType.Separate
    )
    filled: Any = gen.filled(threshold, np.inf)
    points_list, offsets_list = filled[0], filled[1]
    polys = []
    for pts, offs in zip(points_list, offsets_list, strict=True):
        rings = [pts[offs[k] : offs[k + 1]] for k in range(len(offs) - 1)]
        if rings and len(rings[0]) >= 4:
            polys.append(Polygon(rings[0], [r for r in rings[1:] if len(r) >= 4]).buffer(0))
    if not polys:
        return Polygon()
    return shapely.union_all(polys).intersection(region)
