"""Bad scenario and density input: one clear error naming the file and the key; nothing half loaded."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from companion.coverage import (
    DensityError,
    InputError,
    PolygonDensity,
    RasterDensity,
    Scenario,
    ScenarioError,
    load_density_file,
    shipped_scenarios,
)

GOOD = """
name = "t"
[region]
polygon = [[-100, -100], [100, -100], [100, 100], [-100, 100]]
[[density.gaussian]]
weight = 1.0
center = [0.0, 0.0]
scale = [20.0, 30.0]
[objective]
baseline = 1000.0
[[drone]]
id = 1
x = 0.0
y = 0.0
z = 40.0
"""


def write(tmp_path: Path, text: str, name: str = "s.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_good_file_loads(tmp_path: Path) -> None:
    sc = Scenario.load(write(tmp_path, GOOD))
    assert sc.drones[0].free == frozenset({"x", "y", "z"})
    assert sc.objective.aoi_threshold == pytest.approx(math.exp(-1))


@pytest.mark.parametrize(
    ("change", "key", "words"),
    [
        (("z = 40.0", "z = 40.0 ="), "", "not valid TOML"),
        (("[objective]", "[objective]\nbaselin = 3"), "objective.baselin", "not a known key"),
        (("weight = 1.0", 'weight = "heavy"'), "density.gaussian[0].weight", "must be a number"),
        (("scale = [20.0, 30.0]", "scale = [-20.0, 30.0]"), "density.gaussian[0].scale", "positive"),
        (("scale = [20.0, 30.0]", "scale = [0.0, 30.0]"), "density.gaussian[0].scale", "positive"),
        (("center = [0.0, 0.0]", "center = [nan, 0.0]"), "density.gaussian[0].center", "finite"),
        (("z = 40.0", "z = nan"), "drone[0].z", "finite"),
        (("baseline = 1000.0", "baseline = 1000.0\ngsd_cm = 2.0"), "objective.gsd_cm", "not both"),
        (('[[density.gaussian]]\nweight = 1.0\ncenter = [0.0, 0.0]\nscale = [20.0, 30.0]\n', "[density]\n"), "density", "empty"),
        (("[region]\npolygon = [[-100, -100], [100, -100], [100, 100], [-100, 100]]",
          "[region]\npolygon = [[-100, -100], [100, 100], [100, -100], [-100, 100]]"), "region.polygon", "not a simple polygon"),
        (("x = 0.0", 'x = 0.0\nfree = ["x", "roll"]'), "drone[0].free", "unknown variable"),
        (("x = 0.0", 'x = 0.0\nfree = ["yaw"]\nview_angle = { yaw_deg = 90.0 }'), "drone[0].view_angle.yaw_deg", "must not also"),
        (("z = 40.0", "z = 40.0\nfocal_mm = 500.0"), "drone[0].focal_mm", "outside the focal range"),
        (("[objective]", '[density]\nfile = "missing.json"\n[objective]'), "density", "exactly one"),
    ],
)
def test_bad_scenario_names_file_and_key(tmp_path: Path, change: tuple[str, str], key: str, words: str) -> None:
    old, new = change
    assert old in GOOD
    path = write(tmp_path, GOOD.replace(old, new, 1))
    with pytest.raises(ScenarioError) as info:
        Scenario.load(path)
    message = str(info.value)
    assert str(path) in message
    assert info.value.key == key, message
    assert words in message


def test_density_file_that_is_missing_is_named(tmp_path: Path) -> None:
    text = GOOD.replace('[[density.gaussian]]\nweight = 1.0\ncenter = [0.0, 0.0]\nscale = [20.0, 30.0]\n',
                        '[density]\nfile = "missing.json"\n')
    with pytest.raises(ScenarioError) as info:
        Scenario.load(write(tmp_path, text))
    assert "missing.json" in str(info.value) and "no such file" in str(info.value)


def test_unknown_scenario_name_lists_the_shipped_ones() -> None:
    with pytest.raises(ScenarioError, match="paper-case-2"):
        Scenario.load("paper-case-99")


def test_shipped_scenarios_load_from_any_directory(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    names = shipped_scenarios()
    for required in ("paper-case-1", "paper-case-2", "paper-case-3", "paper-case-4",
                     "paper-case-4-no-avoidance", "paper-case-4-avoid-3d"):
        assert required in names
    for name in names:
        sc = Scenario.load(name)
        for d in sc.drones:
            assert d.initial.focal_mm == 8.0 or "case" not in name
    case4 = Scenario.load("paper-case-4")
    assert case4.avoidance is not None and case4.avoidance.distance == "horizontal"
    assert Scenario.load("paper-case-4-avoid-3d").avoidance.distance == "3d"  # type: ignore[union-attr]
    assert Scenario.load("paper-case-4-no-avoidance").avoidance is None


# -- density files ------------------------------------------------------------------------------------

ORIGIN = (47.397742, 8.545594, 488.0)


def test_json_density_same_fields_as_scenario(tmp_path: Path) -> None:
    path = write(tmp_path, json.dumps({"gaussian": [{"weight": 2, "center": [1, 2], "scale": [3, 4]}]}), "d.json")
    density = load_density_file(path)
    assert density.value(np.array([[1.0, 2.0]]))[0] == pytest.approx(2.0)


def test_geojson_polygons_are_converted_about_the_origin(tmp_path: Path) -> None:
    lat0, lon0, _ = ORIGIN
    # WGS84 radii of curvature at lat0, written out independently of the geodesy library
    a, e2 = 6_378_137.0, 6.69437999014e-3
    s2 = math.sin(math.radians(lat0)) ** 2
    meridian, normal = a * (1 - e2) / (1 - e2 * s2) ** 1.5, a / math.sqrt(1 - e2 * s2)
    dlat = math.degrees(100 / meridian)
    dlon = math.degrees(100 / (normal * math.cos(math.radians(lat0))))
    ring = [[lon0, lat0], [lon0 + dlon, lat0], [lon0 + dlon, lat0 + dlat], [lon0, lat0 + dlat], [lon0, lat0]]
    doc = {"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {"weight": 3.0}, "geometry": {"type": "Polygon", "coordinates": [ring]}}]}
    density = load_density_file(write(tmp_path, json.dumps(doc), "d.geojson"), ORIGIN)
    assert isinstance(density, PolygonDensity)
    poly = density.polygons[0].polygon
    assert poly.area == pytest.approx(100 * 100, rel=5e-4)
    minx, miny, _, _ = poly.bounds
    assert abs(minx) < 0.01 and abs(miny) < 0.01
    assert density.value(np.array([[50.0, 50.0], [150.0, 50.0]])).tolist() == [3.0, 0.0]


def test_raster_npy_and_png_with_sidecar(tmp_path: Path) -> None:
    values = np.zeros((4, 8))
    values[0, 7] = 1.0  # north-east corner cell
    np.save(tmp_path / "r.npy", values)
    (tmp_path / "r.json").write_text(json.dumps({"bounds": [0, 0, 80, 40], "scale": 2.0}))
    density = load_density_file(tmp_path / "r.npy")
    assert isinstance(density, RasterDensity)
    assert density.value(np.array([[75.0, 35.0], [5.0, 5.0]])).tolist() == [2.0, 0.0]
    import matplotlib.image

    matplotlib.image.imsave(tmp_path / "p.png", values, cmap="gray", vmin=0, vmax=1)
    (tmp_path / "p.json").write_text(json.dumps({"bounds": [0, 0, 80, 40]}))
    png = load_density_file(tmp_path / "p.png")
    assert png.value(np.array([[75.0, 35.0]]))[0] == pytest.approx(1.0)


@pytest.mark.parametrize(
    ("name", "content", "key", "words"),
    [
        ("d.json", "{not json", "", "not valid JSON"),
        ("d.json", json.dumps({"gaussian": []}), "gaussian", "non-empty"),
        ("d.json", json.dumps({}), "", "empty"),
        ("d.json", json.dumps({"gaussian": [{"weight": 1, "center": [0, 0], "scale": [0, 1]}]}), "gaussian[0].scale", "positive"),
        ("d.json", json.dumps({"gaussian": [{"weight": 1, "center": [0, 0], "scale": [1, 1], "colour": 1}]}), "gaussian[0].colour", "not a known key"),
        ("d.json", '{"gaussian": [{"weight": NaN, "center": [0, 0], "scale": [1, 1]}]}', "gaussian[0].weight", "finite"),
        ("d.json", json.dumps({"polygon": [{"weight": 1, "polygon": [[0, 0], [1, 1], [1, 0], [0, 1]]}]}), "polygon[0].polygon", "not a simple polygon"),
        ("d.geojson", json.dumps({"type": "FeatureCollection", "features": []}), "features", "empty"),
        ("d.geojson", json.dumps({"type": "FeatureCollection", "features": [{"type": "Feature", "properties": {},
          "geometry": {"type": "Polygon", "coordinates": [[[8.5, 47.3], [8.6, 47.3], [8.6, 47.4], [8.5, 47.3]]]}}]}),
         "features[0].properties.weight", "required"),
    ],
)
def test_bad_density_file(tmp_path: Path, name: str, content: str, key: str, words: str) -> None:
    path = write(tmp_path, content, name)
    with pytest.raises(DensityError) as info:
        load_density_file(path, ORIGIN)
    assert str(path) in str(info.value)
    assert info.value.key == key, str(info.value)
    assert words in str(info.value)


def test_raster_without_bounds_and_huge_files(tmp_path: Path) -> None:
    np.save(tmp_path / "r.npy", np.ones((3, 3)))
    with pytest.raises(DensityError, match="sidecar"):
        load_density_file(tmp_path / "r.npy")
    np.save(tmp_path / "big.npy", np.ones((600, 600)))
    (tmp_path / "big.json").write_text(json.dumps({"bounds": [0, 0, 1, 1]}))
    with pytest.raises(DensityError, match="at most"):
        load_density_file(tmp_path / "big.npy")
    np.save(tmp_path / "nan.npy", np.full((2, 2), np.nan))
    (tmp_path / "nan.json").write_text(json.dumps({"bounds": [0, 0, 1, 1]}))
    with pytest.raises(DensityError, match="NaN"):
        load_density_file(tmp_path / "nan.npy")
    with pytest.raises(DensityError, match="no such file"):
        load_density_file(tmp_path / "absent.json")


def test_errors_are_one_type() -> None:
    assert issubclass(DensityError, InputError) and issubclass(ScenarioError, InputError)


def test_every_map_round_trips_through_its_dict_form(tmp_path: Path) -> None:
    """What the operator publishes (``to_dict``) is what a drone parses back: the same φ everywhere."""
    from companion.coverage import parse_density_table

    lat0, lon0, _ = ORIGIN
    ring = [[lon0, lat0], [lon0 + 0.001, lat0], [lon0 + 0.001, lat0 + 0.001], [lon0, lat0 + 0.001], [lon0, lat0]]
    hole = [[lon0 + 0.0004, lat0 + 0.0004], [lon0 + 0.0006, lat0 + 0.0004], [lon0 + 0.0006, lat0 + 0.0006], [lon0 + 0.0004, lat0 + 0.0004]]
    geo = {"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {"weight": 2.0}, "geometry": {"type": "Polygon", "coordinates": [ring, hole]}}]}
    np.save(tmp_path / "r.npy", np.arange(12, dtype=float).reshape(3, 4))
    (tmp_path / "r.json").write_text(json.dumps({"bounds": [-40, -30, 40, 30]}))
    maps = [
        Scenario.load("paper-case-2").density,
        load_density_file(write(tmp_path, json.dumps(geo), "g.geojson"), ORIGIN),
        load_density_file(tmp_path / "r.npy"),
    ]
    probe = np.random.default_rng(3).uniform(-90, 90, size=(500, 2))
    for density in maps:
        again = parse_density_table(json.loads(json.dumps(density.to_dict())), "<mesh>", "")
        np.testing.assert_array_equal(again.value(probe), density.value(probe))
    assert maps[1].value(np.array([[40.0, 55.0]]))[0] == 0.0  # the hole survives
