"""Malformed density files, one per kind of mistake an operator makes, with the field each must name."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import numpy as np

GOOD_TERM = {"weight": 1.0, "center": [0.0, 0.0], "scale": [20.0, 20.0]}


def _json(name: str, text: str) -> Callable[[Path], Path]:
    def make(d: Path) -> Path:
        p = d / name
        p.write_text(text)
        return p
    return make


def _raster_without_bounds(d: Path) -> Path:
    np.save(d / "heat.npy", np.ones((4, 4)))
    (d / "heat.json").write_text(json.dumps({"scale": 2.0}))  # sidecar present, bounds missing
    return d / "heat.npy"


def _huge_file(d: Path) -> Path:
    p = d / "huge.json"
    with p.open("w") as f:  # 17 MiB of valid JSON: refused by size before it is parsed
        f.write('{"gaussian": [')
        f.write(", ".join([json.dumps(GOOD_TERM)] * 300_000))
        f.write("]}")
    return p


def _huge_raster(d: Path) -> Path:
    np.save(d / "big.npy", np.ones((600, 600)))
    (d / "big.json").write_text(json.dumps({"bounds": [-100, -100, 100, 100]}))
    return d / "big.npy"


def _term(**change: object) -> str:
    return json.dumps({"gaussian": [{**GOOD_TERM, **change}]})


#: (id, file maker, file named in the message (its name), field named in the message, words)
BAD_MAPS: list[tuple[str, Callable[[Path], Path], str, str, str]] = [
    ("syntax", _json("syntax.json", '{"gaussian": [{"weight": 1.0,'), "syntax.json", "", "not valid JSON"),
    ("syntax-toml", _json("syntax.toml", "[density\nweight = 1"), "syntax.toml", "", "not valid TOML"),
    ("unknown-key", _json("unknown.json", _term(colour="red")), "unknown.json", "gaussian[0].colour",
     "not a known key"),
    ("wrong-type", _json("type.json", _term(weight="heavy")), "type.json", "gaussian[0].weight", "must be a number"),
    ("nan", _json("nan.json", _term(center=[float("nan"), 0.0])), "nan.json", "gaussian[0].center", "finite"),
    ("negative-scale", _json("neg.json", _term(scale=[-5.0, 20.0])), "neg.json", "gaussian[0].scale", "positive"),
    ("empty", _json("empty.json", "{}"), "empty.json", "", "empty"),
    ("empty-terms", _json("noterms.json", '{"gaussian": []}'), "noterms.json", "gaussian", "non-empty"),
    ("raster-without-bounds", _raster_without_bounds, "heat.json", "bounds", "required"),
    ("huge-file", _huge_file, "huge.json", "", "limited to"),
    ("huge-raster", _huge_raster, "big.npy", "", "at most"),
    ("too-many-terms", _json("many.json", json.dumps({"gaussian": [GOOD_TERM] * 300})), "many.json", "gaussian",
     "at most 256"),
]
