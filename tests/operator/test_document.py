"""Density documents (``companion.operator.document``): scenarios, map files, TOML, GeoJSON and raster maps;
errors naming the file and field."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from companion.coverage import InputError, Scenario, parse_density_table
from companion.operator.connect import OperatorSettings
from companion.operator.document import load_plan

ORIGIN = (47.397742, 8.545594, 488.0)


GAUSS = {"gaussian": [{"weight": 1.0, "center": [0.0, 0.0], "scale": [20.0, 20.0]}]}


# a small region keeps the engine's checks (density mass, area of interest) fast
SMALL = OperatorSettings(origin=ORIGIN, region=[[-60, -60], [60, -60], [60, 60], [-60, 60]],
                         objective={"baseline": 1000.0}, source="op.toml")


def write(path: Path, data: Any) -> Path:
    path.write_text(data if isinstance(data, str) else json.dumps(data))
    return path


# ------------------------------------------------------------------------------------ density files
def test_a_shipped_scenario_is_a_density_document() -> None:
    plan = load_plan("paper-case-2", OperatorSettings())
    sc = Scenario.load("paper-case-2")
    assert plan.wire == sc.density.to_dict()
    assert plan.region == ((-200.0, -200.0), (200.0, -200.0), (200.0, 200.0), (-200.0, 200.0))
    assert plan.origin == ORIGIN and plan.objective.baseline == 1000.0 and plan.objective.target_coverage == 0.93
    assert plan.aoi_area_m2 == pytest.approx(sc.area_of_interest.area)


def test_map_file_takes_the_rest_from_the_scenario_or_the_config(tmp_path: Path) -> None:
    f = write(tmp_path / "m.json", GAUSS)
    cfg = OperatorSettings(origin=ORIGIN, region=[[-50, -50], [50, -50], [50, 50], [-50, 50]],
                           objective={"gsd_cm": 2.0, "aoi_threshold": 0.5}, source="op.toml")
    p = load_plan(f, cfg)
    assert p.objective.gsd_cm == 2.0 and p.objective.baseline is None and p.region_area_m2 == 10_000.0
    assert p.publish_kwargs()["gsd_cm"] == 2.0


@pytest.mark.parametrize(("doc", "settings", "field"), [
    ({"gaussian": [{"weight": 1.0, "center": [0, 0], "scale": [0, 20]}]}, OperatorSettings(origin=ORIGIN),
     "gaussian[0].scale"),
    ({"gaussian": [{"weight": 1.0, "center": [0, 0], "scale": [5, 5], "colour": 1}]},
     OperatorSettings(origin=ORIGIN), "gaussian[0].colour"),
    (GAUSS, OperatorSettings(), "origin"),
    (GAUSS, OperatorSettings(origin=ORIGIN), "region"),
])
def test_bad_map_names_the_file_and_field(tmp_path: Path, doc: Any, settings: OperatorSettings, field: str) -> None:
    f = write(tmp_path / "m.json", doc)
    with pytest.raises(InputError) as err:
        load_plan(f, settings)
    assert err.value.source == str(f) and err.value.key == field


def test_toml_document_errors_name_the_key(tmp_path: Path) -> None:
    f = write(tmp_path / "d.toml", "[[density.gaussian]]\nweight = 1.0\ncenter = [0.0, 0.0]\nscale = [10.0, 10.0]\n"
                                   "[objective]\nbaseline = 1000.0\naoi_threshold = 5.0\n")
    with pytest.raises(InputError) as err:
        load_plan(f, SMALL)  # region and origin from the operator config
    assert err.value.source == str(f) and err.value.key == "objective.aoi_threshold"
    assert "empty area of interest" in err.value.message
    far = write(tmp_path / "far.toml", "[[density.gaussian]]\nweight = 1.0\ncenter = [5000.0, 0.0]\n"
                                       "scale = [10.0, 10.0]\n")
    with pytest.raises(InputError) as err:
        load_plan(far, SMALL)
    assert err.value.key == "density" and "no weight inside the region" in err.value.message
    typo = write(tmp_path / "typo.toml", "[[density.gaussian]]\nweight = 1.0\ncenter = [0.0, 0.0]\n"
                                         "scale = [10.0, 10.0]\n[objectives]\nbaseline = 1.0\n")
    with pytest.raises(InputError) as err:
        load_plan(typo, SMALL)
    assert err.value.key == "objectives"


def test_origin_must_agree_with_the_operator_config(tmp_path: Path) -> None:
    with pytest.raises(InputError) as err:
        load_plan("paper-case-2", OperatorSettings(origin=(47.0, 8.0, 488.0), source="op.toml"))
    assert "origin" in err.value.key and "differs" in err.value.message


def test_polygon_and_raster_maps_go_on_the_mesh_as_polygons(tmp_path: Path) -> None:
    poly = write(tmp_path / "p.json", {"polygon": [{"weight": 2.0, "polygon": [[0, 0], [40, 0], [40, 30]]}]})
    p = load_plan(poly, SMALL)
    assert p.wire == {"polygon": [{"weight": 2.0, "polygon": [[0.0, 0.0], [40.0, 0.0], [40.0, 30.0]]}]}
    assert p.aoi_area_m2 == pytest.approx(600.0)
    np.save(tmp_path / "r.npy", np.array([[0.0, 1.0], [2.0, 0.0]]))
    write(tmp_path / "r.json", {"bounds": [-50, -50, 50, 50], "scale": 1.0})
    r = load_plan(tmp_path / "r.npy", SMALL)
    cells = {(c["weight"], tuple(map(tuple, c["polygon"]))) for c in r.wire["polygon"]}
    assert cells == {(1.0, ((0.0, 0.0), (50.0, 0.0), (50.0, 50.0), (0.0, 50.0))),
                     (2.0, ((-50.0, -50.0), (0.0, -50.0), (0.0, 0.0), (-50.0, 0.0)))}
    m = parse_density_table(r.wire, "wire", "density")  # what a drone parses
    assert m.value(np.array([[25.0, 25.0], [-25.0, -25.0], [25.0, -25.0]])).tolist() == [1.0, 2.0, 0.0]


def test_geojson_holes_and_oversized_maps_are_refused(tmp_path: Path) -> None:
    ring = [[8.5440, 47.3970], [8.5470, 47.3970], [8.5470, 47.3985], [8.5440, 47.3985], [8.5440, 47.3970]]
    hole = [[8.5450, 47.3975], [8.5460, 47.3975], [8.5460, 47.3980], [8.5450, 47.3975]]
    gj = {"type": "FeatureCollection", "features": [{"type": "Feature", "properties": {"weight": 1.0},
                                                     "geometry": {"type": "Polygon", "coordinates": [ring, hole]}}]}
    with pytest.raises(InputError) as err:
        load_plan(write(tmp_path / "h.geojson", gj), SMALL)
    assert err.value.key == "polygon[0]" and "hole" in err.value.message
    gj["features"][0]["geometry"]["coordinates"] = [ring]  # type: ignore[index]
    ok = load_plan(write(tmp_path / "ok.geojson", gj), SMALL)
    assert len(ok.wire["polygon"]) == 1 and ok.aoi_area_m2 > 0
    many = {"polygon": [{"weight": 1.0, "polygon": [[i, j], [i + 1, j], [i + 1, j + 1], [i, j + 1]]}
                        for i in range(-40, 40, 2) for j in range(-30, 30, 2)]}  # 1200 squares
    with pytest.raises(InputError) as err:
        load_plan(write(tmp_path / "many.json", many), SMALL)
    assert err.value.key == "density" and "too large for the mesh" in err.value.message


def test_region_beyond_the_mesh_vertex_cap_is_refused(tmp_path: Path) -> None:
    ring = [[100 * math.cos(2 * math.pi * k / 80), 100 * math.sin(2 * math.pi * k / 80)] for k in range(80)]
    cfg = OperatorSettings(origin=ORIGIN, region=ring, objective={"baseline": 1000.0}, source="op.toml")
    with pytest.raises(InputError) as err:
        load_plan(write(tmp_path / "m.json", GAUSS), cfg)
    assert err.value.source == "op.toml" and err.value.key == "region.polygon" and "64" in err.value.message
