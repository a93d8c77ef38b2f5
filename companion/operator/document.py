"""``density set FILE``: read a density file, complete it, check it with the coverage engine, and build
exactly what goes on the mesh — all before any session is opened, so a refused file never reaches a drone.

FILE is either (or the name of a shipped scenario, e.g. ``paper-case-2``)

- a density **document** (``.toml``): the scenario's keys ``[region]``, ``[density]``, ``[objective]``,
  ``[origin]`` (a whole scenario file works; its ``[[drone]]``, ``[limits]``, ``[camera]``,
  ``[avoidance]`` and ``[control]`` belong to the companions and are not published), or
- a density **map** in any format of docs/density.md (``.json``, ``.geojson``, ``.npy``, ``.png``).

What the file does not give comes from ``--scenario`` (a path or shipped name), then from the operator
config (``[region]``, ``[objective]``, ``scenario``). The origin must agree wherever it is stated.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey
from shapely.geometry import Polygon

from companion.coverage import (
    CoverageProblem,
    DensityMap,
    GaussianMixture,
    InputError,
    PolygonDensity,
    RasterDensity,
    Scenario,
    load_density_file,
    parse_density_table,
)
from companion.coverage.density_files import polygon_from_ring
from companion.coverage.errors import DensityError
from companion.coverage.fields import Fields
from companion.coverage.scenario import resolve_scenario_path, shipped_scenarios
from companion.operator.connect import OperatorSettings, Origin, parse_origin
from mesh import DensityConfig, InvalidMessage, keys, sign

DEFAULT_AOI_THRESHOLD = math.exp(-1.0)
ORIGIN_TOL_DEG = 1e-7  # the drones' own tolerance (mesh.node.same_origin)
ORIGIN_TOL_M = 0.01
#: scenario tables that configure the companions, not the operator's map: accepted and not published
COMPANION_TABLES = ("name", "drone", "limits", "camera", "avoidance", "control")


@dataclass(frozen=True)
class ObjectiveSpec:
    """The objective as published: exactly one of ``baseline`` (Y, m²/pixel) and ``gsd_cm``."""

    baseline: float | None
    gsd_cm: float | None
    aoi_threshold: float
    target_coverage: float | None

    @property
    def baseline_m2_per_px(self) -> float:
        """Y of eq. 11 (from the GSD as (gsd/100)² m²/pixel)."""
        return self.baseline if self.baseline is not None else (float(self.gsd_cm or 0.0) / 100.0) ** 2


@dataclass(frozen=True)
class DensityPlan:
    """A checked density configuration, ready to sign and publish."""

    source: str
    region: tuple[tuple[float, float], ...]
    wire: dict[str, Any]  # the density description on the mesh (parse_density_table's format)
    density: DensityMap  # the engine's map parsed back from `wire`, as a drone will parse it
    objective: ObjectiveSpec
    origin: Origin
    aoi_area_m2: float
    region_area_m2: float

    def publish_kwargs(self) -> dict[str, Any]:
        """Keyword arguments of ``OperatorClient.publish_density``."""
        o = self.objective
        return {"region": self.region, "density": self.wire, "origin": self.origin, "baseline": o.baseline,
                "gsd_cm": o.gsd_cm, "aoi_threshold": o.aoi_threshold, "target_coverage": o.target_coverage}


def load_plan(path: str | Path, settings: OperatorSettings, scenario: str | None = None) -> DensityPlan:
    """Read and check FILE (see the module doc); raises InputError naming the file and the field."""
    path = Path(path)
    if not path.exists() and "/" not in str(path) and str(path).removesuffix(".toml") in shipped_scenarios():
        path = resolve_scenario_path(path)  # `density set paper-case-2`: a shipped scenario's map
    source = str(path)
    sc = _load_scenario(scenario or settings.scenario)
    doc: dict[str, Any] = {}
    if path.suffix.lower() == ".toml":
        doc = _read_toml(path)
    top = Fields(doc, source, "", DensityError)

    origin = _origin(top, source, settings, sc)
    if path.suffix.lower() == ".toml":
        if not top.has("density"):
            raise DensityError(source, "density", "is required (a [density] table, as in a scenario)")
        raw_density = top.raw("density")
        density = parse_density_table(raw_density, source, "density", origin, path.parent)
    else:
        density = load_density_file(path, origin)

    region = _region(top, source, settings, sc)
    objective = _objective(top, source, settings, sc)
    for name in COMPANION_TABLES:
        top.raw(name, None)
    top.done()
    return check_plan(source, region, density, objective, origin)


def check_plan(source: str, region_pts: tuple[tuple[float, float], ...], density: DensityMap,
               objective: ObjectiveSpec, origin: Origin) -> DensityPlan:
    """The engine's checks: the wire form round-trips, the map has weight and an area of interest in Q,
    and the signed message fits the mesh's caps."""
    region = Polygon(region_pts)
    wire = wire_density(density, source)
    _check_wire(source, region_pts, wire, objective, origin)  # cheap: before the engine's integrals
    try:
        parsed = parse_density_table(wire, source, "density")
    except DensityError as exc:  # the conversion itself produced something the engine refuses
        raise DensityError(source, "density", f"cannot be sent over the mesh: {exc.message}") from None
    _same_values(density, parsed, region, source)
    problem = CoverageProblem(region, parsed, objective.baseline_m2_per_px)
    if not problem.density_mass > 0:
        raise DensityError(source, "density", "has no weight inside the region (the map and the region do not "
                                              "overlap)")
    aoi = parsed.area_of_interest(region, objective.aoi_threshold)
    if aoi.is_empty or not aoi.area > 0:
        peak = float(np.max(parsed.value(_grid(region, 81))))
        raise DensityError(source, "objective.aoi_threshold",
                           f"{objective.aoi_threshold:g} leaves an empty area of interest (the density peaks "
                           f"near {peak:.3g} inside the region)")
    return DensityPlan(source, region_pts, wire, parsed, objective, origin, float(aoi.area), float(region.area))


def wire_density(density: DensityMap, source: str) -> dict[str, Any]:
    """The map as the mesh carries it: a Gaussian mixture or weighted swarm-frame polygons (what every
    drone parses with ``parse_density_table``). GeoJSON is sent converted; a raster as its non-zero cells."""
    if isinstance(density, GaussianMixture):
        return density.to_dict()
    if isinstance(density, PolygonDensity):
        items = []
        for i, wp in enumerate(density.polygons):
            if wp.polygon.interiors:
                raise DensityError(source, f"polygon[{i}]", "has a hole; maps with holes cannot be sent over "
                                                            "the mesh (split the polygon)")
            items.append({"weight": wp.weight, "polygon": [[float(x), float(y)] for x, y in
                                                            list(wp.polygon.exterior.coords)[:-1]]})
        return {"polygon": items}
    if isinstance(density, RasterDensity):
        rows, cols = density.values.shape
        x0, y0, x1, y1 = density.bounds
        dx, dy = (x1 - x0) / cols, (y1 - y0) / rows
        cells = []
        for r in range(rows):
            for c in range(cols):
                v = float(density.values[r, c])
                if v > 0:
                    top = y1 - r * dy
                    xa, xb, ya = x0 + c * dx, x0 + (c + 1) * dx, top - dy
                    cells.append({"weight": v, "polygon": [[xa, ya], [xb, ya], [xb, top], [xa, top]]})
        return {"polygon": cells}
    raise DensityError(source, "density", f"a {type(density).__name__} cannot be sent over the mesh")


# ------------------------------------------------------------------------------------ pieces
def _read_toml(path: Path) -> dict[str, Any]:
    source = str(path)
    if not path.is_file():
        raise DensityError(source, "", "no such file")
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise DensityError(source, "", f"is not valid TOML: {exc}") from None
    except UnicodeDecodeError as exc:
        raise DensityError(source, "", f"is not UTF-8 text: {exc}") from None


def _load_scenario(name: str | None) -> Scenario | None:
    return Scenario.load(name) if name else None


def _close(a: Origin, b: Origin) -> bool:
    return (abs(a[0] - b[0]) <= ORIGIN_TOL_DEG and abs(a[1] - b[1]) <= ORIGIN_TOL_DEG
            and abs(a[2] - b[2]) <= ORIGIN_TOL_M)


def _origin(top: Fields, source: str, settings: OperatorSettings, sc: Scenario | None) -> Origin:
    stated: list[tuple[str, str, Origin]] = []  # (source, key, origin), the first one wins
    if settings.origin is not None:
        stated.append((settings.source, "origin", settings.origin))
    sub = top.sub("origin")
    if sub is not None:
        stated.append((source, "origin", parse_origin(sub)))
    if sc is not None and sc.origin is not None:
        stated.append((sc.source, "origin", sc.origin))
    if not stated:
        raise DensityError(source, "origin", "is required: the swarm's geodetic origin, from [origin] in this "
                                             "file, in the operator config, or in --scenario")
    first = stated[0]
    for src, key, o in stated[1:]:
        if not _close(first[2], o):
            raise InputError(src, key, f"{list(o)} differs from {list(first[2])} in {first[0]} "
                                       "(the drones refuse a map for another origin)")
    return first[2]


def _region(top: Fields, source: str, settings: OperatorSettings,
            sc: Scenario | None) -> tuple[tuple[float, float], ...]:
    sub = top.sub("region")
    if sub is not None:
        poly = polygon_from_ring(sub.raw("polygon"), source, "region.polygon")
        sub.done()
        where = (source, "region.polygon")
    elif sc is not None:
        poly, where = sc.region, (sc.source, "region.polygon")
    elif settings.region is not None:
        poly = polygon_from_ring(settings.region, settings.source, "region.polygon")
        where = (settings.source, "region.polygon")
    else:
        raise DensityError(source, "region", "is required: [region] polygon in this file, --scenario, or "
                                             "[region] in the operator config")
    if poly.interiors:
        raise InputError(*where, "must not have holes")
    pts = tuple((float(x), float(y)) for x, y in list(poly.exterior.coords)[:-1])
    if len(pts) > 64:
        raise InputError(*where, f"has {len(pts)} vertices; the mesh carries at most 64 (simplify it)")
    return pts


def _objective(top: Fields, source: str, settings: OperatorSettings, sc: Scenario | None) -> ObjectiveSpec:
    sub = top.sub("objective")
    if sub is not None:
        return parse_objective(sub)
    if sc is not None:
        o = sc.objective
        return ObjectiveSpec(None if o.gsd_cm is not None else o.baseline_m2_per_px, o.gsd_cm, o.aoi_threshold,
                             o.target_coverage)
    if settings.objective is not None:
        return parse_objective(Fields(settings.objective, settings.source, "objective", DensityError))
    raise DensityError(source, "objective", "is required: [objective] baseline (or gsd_cm) in this file, "
                                            "--scenario, or [objective] in the operator config")


def parse_objective(f: Fields) -> ObjectiveSpec:
    """An ``[objective]`` table as in a scenario (docs/scenario.md)."""
    if f.has("baseline") and f.has("gsd_cm"):
        raise f.fail("gsd_cm", "give either baseline or gsd_cm, not both")
    if not (f.has("baseline") or f.has("gsd_cm")):
        raise f.fail("baseline", "is required (or give gsd_cm)")
    spec = ObjectiveSpec(
        baseline=f.number("baseline", None, positive=True),
        gsd_cm=f.number("gsd_cm", None, positive=True),
        aoi_threshold=float(f.number("aoi_threshold", DEFAULT_AOI_THRESHOLD, positive=True)),
        target_coverage=f.number("target_coverage", None, positive=True, maximum=1.0),
    )
    f.raw("keep_footprints_inside", None)  # a companion-side setting in a scenario: not published
    f.done()
    return spec


def _grid(region: Polygon, n: int) -> np.ndarray:
    x0, y0, x1, y1 = region.bounds
    xs, ys = np.meshgrid(np.linspace(x0, x1, n), np.linspace(y0, y1, n))
    return np.stack([xs.ravel(), ys.ravel()], axis=-1)


def _same_values(a: DensityMap, b: DensityMap, region: Polygon, source: str) -> None:
    # off the regular grid, so that no sample sits on a polygon or raster cell edge (measure zero, where
    # a raster's half-open cells and closed polygons legitimately differ)
    x0, y0, x1, y1 = region.bounds
    pts = _grid(region, 61) + np.array([(x1 - x0) * 0.0031831, (y1 - y0) * 0.0027183])
    va, vb = a.value(pts), b.value(pts)
    scale = max(float(np.max(np.abs(va))), 1e-300)
    if not np.allclose(va, vb, rtol=1e-9, atol=1e-12 * scale):
        raise DensityError(source, "density", "changes when converted for the mesh (drones would run another "
                                              "map); please report this")


def _check_wire(source: str, region: tuple[tuple[float, float], ...], wire: dict[str, Any],
                objective: ObjectiveSpec, origin: Origin) -> None:
    """Build and sign the message as the operator will (with a throwaway key: same size) to apply the
    mesh's validation and size caps here, naming the file, instead of failing after connecting."""
    o = objective
    try:
        msg = DensityConfig(boot_id=1, seq=1, t=0.0, region=region, density=wire, origin=origin, baseline=o.baseline,
                            gsd_cm=o.gsd_cm, aoi_threshold=o.aoi_threshold, target_coverage=o.target_coverage)
        sign(msg, keys.density_key("default"), _THROWAWAY)
    except InvalidMessage as exc:
        key = "region.polygon" if exc.reason == "bad_polygon" else "density"
        if exc.reason == "too_large":
            raise DensityError(source, key, f"is too large for the mesh ({exc.detail}; the cap is "
                                                 "32 KiB and 4096 values): use fewer terms or polygons, or a "
                                                 "coarser raster") from None
        raise DensityError(source, key, f"is refused by the mesh's validation: {exc}") from None


_THROWAWAY = Ed25519PrivateKey.generate()


def describe(wire: Mapping[str, Any]) -> str:
    """One line: what kind of map and how many terms."""
    if "gaussian" in wire:
        return f"Gaussian mixture, {len(wire['gaussian'])} term(s)"
    if "polygon" in wire:
        return f"weighted polygons, {len(wire['polygon'])} polygon(s)"
    return ", ".join(sorted(wire))
