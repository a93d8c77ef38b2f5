"""Reading density maps from files and tables (formats in docs/density.md).

- a table with ``gaussian = [{weight, center, scale}, ...]`` (the scenario's ``[[density.gaussian]]``,
  or a ``.json`` file with the same fields);
- a table with ``polygon = [{weight, polygon = [[x, y], ...]}, ...]`` in the swarm frame (metres);
- RFC 7946 GeoJSON (``.geojson``, or a JSON FeatureCollection): Polygon / MultiPolygon features in
  longitude/latitude, ``properties.weight`` > 0, converted about the swarm's geodetic origin (pymap3d);
- a raster: ``.npy`` (2-D array) or ``.png`` (grey level 0–1) with a sidecar ``<name>.json`` holding
  ``{"bounds": [x_min, y_min, x_max, y_max], "scale": s}`` (metres; weight = s × value; row 0 north).

Every failure is one :class:`DensityError` naming the file and the field; nothing is half loaded.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
from shapely.geometry import Polygon
from shapely.validation import explain_validity

from companion.coverage.density import (
    DensityMap,
    GaussianMixture,
    GaussianTerm,
    PolygonDensity,
    RasterDensity,
    WeightedPolygon,
)
from companion.coverage.errors import DensityError
from companion.coverage.fields import Fields, check_number

#: Geodetic origin of the swarm frame: latitude, longitude (degrees), altitude (m AMSL).
Origin = tuple[float, float, float]

MAX_FILE_BYTES = 16 * 1024 * 1024
MAX_GAUSSIANS = 256
MAX_POLYGONS = 4096
MAX_VERTICES = 20_000
MAX_RASTER_CELLS = 256 * 256


def load_density_file(path: str | Path, origin: Origin | None = None) -> DensityMap:
    """A density map from a file (format chosen by its suffix and content)."""
    path = Path(path)
    source = str(path)
    if not path.is_file():
        raise DensityError(source, "", "no such file")
    size = path.stat().st_size
    if size > MAX_FILE_BYTES:
        raise DensityError(source, "", f"is {size} bytes; density files are limited to {MAX_FILE_BYTES}")
    suffix = path.suffix.lower()
    if suffix in (".npy", ".png"):
        return _load_raster(path, source)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError as exc:
        raise DensityError(source, "", f"is not UTF-8 text: {exc}") from None
    except json.JSONDecodeError as exc:
        raise DensityError(source, "", f"is not valid JSON: line {exc.lineno} column {exc.colno}: {exc.msg}") from None
    if (isinstance(data, dict) and data.get("type") == "FeatureCollection") or suffix == ".geojson":
        return parse_geojson(data, source, origin)
    return parse_density_table(data, source, "", origin, path.parent)


def parse_density_table(
    table: Any, source: str, path: str, origin: Origin | None = None, base_dir: Path | None = None
) -> DensityMap:
    """A density map from a scenario's ``[density]`` table or a JSON object of the same shape."""
    fields = Fields(table, source, path, DensityError)
    known = ("gaussian", "polygon", "raster", "file")
    kinds = [k for k in known if fields.has(k)]
    if len(kinds) != 1:
        for k in fields.table:
            if k not in known:
                raise fields.fail(k, "is not a known key (use gaussian, polygon, raster or file)")
        raise DensityError(
            source, path, "must give exactly one of gaussian, polygon, raster or file" +
            (f" (got {', '.join(kinds)})" if kinds else " (the map is empty)")
        )
    kind = kinds[0]
    if kind == "raster":
        raster = fields.sub("raster", optional=False)
        fields.done()
        assert raster is not None
        values = raster.raw("values")
        bounds = raster.raw("bounds")
        raster.done()
        return _raster_from_arrays(values, bounds, 1.0, source, raster.key("values"), raster.key("bounds"))
    if kind == "file":
        name = fields.string("file")
        fields.done()
        target = Path(name) if Path(name).is_absolute() else (base_dir or Path.cwd()) / name
        return load_density_file(target, origin)
    items = fields.raw(kind)
    fields.done()
    if not isinstance(items, list) or not items:
        raise DensityError(source, fields.key(kind), "must be a non-empty list")
    if kind == "gaussian":
        if len(items) > MAX_GAUSSIANS:
            raise DensityError(source, fields.key(kind), f"has {len(items)} terms; at most {MAX_GAUSSIANS}")
        terms = []
        for index, item in enumerate(items):
            f = Fields(item, source, f"{fields.key(kind)}[{index}]", DensityError)
            weight = f.number("weight", positive=True)
            center = f.pair("center")
            scale = f.pair("scale")
            if scale[0] <= 0 or scale[1] <= 0:
                raise f.fail("scale", f"must be positive in both axes, got {list(scale)}")
            f.done()
            terms.append(GaussianTerm(weight, center, scale))
        return GaussianMixture(tuple(terms))
    if len(items) > MAX_POLYGONS:
        raise DensityError(source, fields.key(kind), f"has {len(items)} polygons; at most {MAX_POLYGONS}")
    polygons = []
    for index, item in enumerate(items):
        f = Fields(item, source, f"{fields.key(kind)}[{index}]", DensityError)
        weight = f.number("weight", positive=True)
        shell = polygon_from_ring(f.raw("polygon"), source, f.key("polygon"))
        holes_raw = f.raw("holes", [])
        f.done()
        if not isinstance(holes_raw, list):
            raise f.fail("holes", "must be a list of rings")
        holes = [
            polygon_from_ring(h, source, f"{f.key('holes')}[{k}]").exterior.coords for k, h in enumerate(holes_raw)
        ]
        polygon = Polygon(shell.exterior.coords, holes) if holes else shell
        if not polygon.is_valid:
            raise f.fail("holes", f"do not fit inside the polygon ({explain_validity(polygon)})")
        polygons.append(WeightedPolygon(polygon, weight))
    return PolygonDensity(polygons)


def polygon_from_ring(ring: Any, source: str, key: str) -> Polygon:
    """A simple polygon from [[x, y], ...] (closing vertex optional), or a DensityError."""
    if not isinstance(ring, list) or len(ring) < 3:
        raise DensityError(source, key, "must be a list of at least 3 [x, y] vertices")
    if len(ring) > MAX_VERTICES:
        raise DensityError(source, key, f"has {len(ring)} vertices; at most {MAX_VERTICES}")
    coords = []
    for index, vertex in enumerate(ring):
        if not isinstance(vertex, list | tuple) or len(vertex) < 2:
            raise DensityError(source, f"{key}[{index}]", f"must be [x, y], got {vertex!r}")
        fail = _failer(source, f"{key}[{index}]")
        coords.append((check_number(vertex[0], fail, ""), check_number(vertex[1], fail, "")))
    polygon = Polygon(coords)
    if not polygon.is_valid or polygon.area <= 0:
        raise DensityError(source, key, f"is not a simple polygon ({explain_validity(polygon)})")
    return polygon


def parse_geojson(data: Any, source: str, origin: Origin | None) -> PolygonDensity:
    """RFC 7946 polygons (lon, lat) with ``properties.weight``, converted to the swarm frame."""
    import pymap3d

    if origin is None:
        raise DensityError(source, "", "GeoJSON needs the swarm's geodetic origin ([origin] in the scenario)")
    if not isinstance(data, dict) or data.get("type") != "FeatureCollection":
        raise DensityError(source, "type", "must be a GeoJSON FeatureCollection")
    features = data.get("features")
    if not isinstance(features, list) or not features:
        raise DensityError(source, "features", "must be a non-empty list (the map is empty)")
    lat0, lon0, alt0 = origin
    polygons: list[WeightedPolygon] = []
    for index, feature in enumerate(features):
        key = f"features[{index}]"
        if not isinstance(feature, dict) or feature.get("type") != "Feature":
            raise DensityError(source, key, "must be a Feature")
        props = feature.get("properties")
        if not isinstance(props, dict) or "weight" not in props:
            raise DensityError(source, f"{key}.properties.weight", "is required")
        weight = check_number(props["weight"], _failer(source, f"{key}.properties.weight"), "", positive=True)
        geometry = feature.get("geometry")
        if not isinstance(geometry, dict) or geometry.get("type") not in ("Polygon", "MultiPolygon"):
            raise DensityError(source, f"{key}.geometry.type", "must be Polygon or MultiPolygon")
        coordinates = geometry.get("coordinates")
        shells = [coordinates] if geometry["type"] == "Polygon" else coordinates
        if not isinstance(shells, list) or not shells:
            raise DensityError(source, f"{key}.geometry.coordinates", "must be a non-empty list")
        for s_index, rings in enumerate(shells):
            ring_key = f"{key}.geometry.coordinates" + (f"[{s_index}]" if geometry["type"] == "MultiPolygon" else "")
            if not isinstance(rings, list) or not rings:
                raise DensityError(source, ring_key, "must hold at least an outer ring")
            enu_rings = []
            for r_index, ring in enumerate(rings):
                lonlat = polygon_from_ring(ring, source, f"{ring_key}[{r_index}]")
                xs, ys = [], []
                for lon, lat in list(lonlat.exterior.coords)[:-1]:
                    if not (-90 <= lat <= 90 and -180 <= lon <= 180):
                        raise DensityError(
                            source, f"{ring_key}[{r_index}]", f"[{lon}, {lat}] is not a longitude/latitude"
                        )
                    e, n, _ = pymap3d.geodetic2enu(lat, lon, alt0, lat0, lon0, alt0)
                    xs.append(float(e))
                    ys.append(float(n))
                enu_rings.append(list(zip(xs, ys, strict=True)))
            polygon = Polygon(enu_rings[0], enu_rings[1:])
            if not polygon.is_valid:
                raise DensityError(source, ring_key, f"is not a simple polygon ({explain_validity(polygon)})")
            polygons.append(WeightedPolygon(polygon, weight))
    return PolygonDensity(polygons)


def _load_raster(path: Path, source: str) -> RasterDensity:
    sidecar = path.with_suffix(".json")
    if not sidecar.is_file():
        raise DensityError(source, "bounds", f"a raster needs a sidecar {sidecar.name} with bounds and scale")
    try:
        meta = json.loads(sidecar.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise DensityError(str(sidecar), "", f"is not valid JSON: {exc}") from None
    f = Fields(meta, str(sidecar), "", DensityError)
    bounds_raw = f.raw("bounds")
    scale = f.number("scale", 1.0, positive=True)
    f.done()
    if not isinstance(bounds_raw, list) or len(bounds_raw) != 4:
        raise DensityError(str(sidecar), "bounds", "must be [x_min, y_min, x_max, y_max]")
    bounds = bounds_raw
    try:
        if path.suffix.lower() == ".npy":
            values = np.load(path, allow_pickle=False)
        else:
            import matplotlib.image

            image = matplotlib.image.imread(path)
            values = image[..., :3].mean(axis=-1) if image.ndim == 3 else image
    except Exception as exc:  # numpy and PIL raise many kinds for a corrupt file
        raise DensityError(source, "", f"cannot be read as a raster: {exc}") from None
    if np.asarray(values).dtype.kind not in "biuf":
        raise DensityError(source, "", "must be a numeric array")
    return _raster_from_arrays(values, list(bounds), scale, source, "", "bounds")


def _raster_from_arrays(
    values: Any, bounds: Any, scale: float, source: str, values_key: str, bounds_key: str
) -> RasterDensity:
    if not isinstance(bounds, list | tuple) or len(bounds) != 4:
        raise DensityError(source, bounds_key, "must be [x_min, y_min, x_max, y_max]")
    fail = _failer(source, bounds_key)
    b = [check_number(v, fail, "") for v in bounds]
    if not (b[0] < b[2] and b[1] < b[3]):
        raise DensityError(source, bounds_key, f"must have x_min < x_max and y_min < y_max, got {list(bounds)}")
    try:
        array = np.asarray(values, dtype=float)
    except (TypeError, ValueError):
        raise DensityError(source, values_key, "must be a 2-D array of numbers") from None
    if array.ndim != 2 or array.size == 0:
        raise DensityError(source, values_key, f"must be a non-empty 2-D numeric array, got shape {array.shape}")
    if array.size > MAX_RASTER_CELLS:
        raise DensityError(source, values_key, f"has {array.size} cells; at most {MAX_RASTER_CELLS} (resample it)")
    array = array * scale
    if not np.all(np.isfinite(array)):
        raise DensityError(source, values_key, "contains NaN or infinite values")
    if np.any(array < 0):
        raise DensityError(source, values_key, "contains negative weights")
    if not np.any(array > 0):
        raise DensityError(source, values_key, "is all zero (the map is empty)")
    return RasterDensity(array, (b[0], b[1], b[2], b[3]))


def _failer(source: str, key: str) -> Any:
    def fail(_name: str, message: str) -> DensityError:
        return DensityError(source, key, message)

    return fail


