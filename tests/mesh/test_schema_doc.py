"""docs/mesh.md is the mesh's contract: its key table, message tables, drop reasons and configuration
reference are held against the code here, so a key, a wire field, a size cap or a reason that changes
without the page fails. Unit test: it reads the page and builds messages in memory, no session."""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path
from typing import Any

import msgpack
import pytest
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey

from mesh import keys
from mesh.batches import encode_batch
from mesh.config import MeshConfig
from mesh.messages import (
    KINDS,
    REASONS,
    SCHEMA_VERSION,
    Ack,
    CameraSpec,
    Command,
    DensityConfig,
    DroneState,
    DroneStatus,
    ViewAngleConfig,
    size_cap,
)
from mesh.signing import DOMAIN, sign

DOC = Path(__file__).resolve().parents[2] / "docs" / "mesh.md"
COMMON = {"v", "k", "boot", "seq", "t"}
SQUARE = ((0.0, 0.0), (10.0, 0.0), (10.0, 10.0), (0.0, 10.0))

#: one valid message of every kind (a new kind must be added here, and documented)
SAMPLES: dict[str, Any] = {
    "state": DroneState(drone_id=7, boot_id=1, seq=1, t=1.0, x=0.0, y=0.0, z=10.0, yaw=0.0, pan=0.0, tilt=0.0,
                        focal_mm=8.0, vx=0.0, vy=0.0, vz=0.0, speed_limit_m_s=5.0, footprint=SQUARE,
                        camera=CameraSpec(3.0, 5.0, 640, 480)),
    "status": DroneStatus(drone_id=7, boot_id=1, seq=1, t=1.0, mode="idle", config_version=(1, 2)),
    "ack": Ack(drone_id=7, boot_id=1, seq=1, t=1.0, command_id=3, accepted=True),
    "density": DensityConfig(boot_id=1, seq=1, t=1.0, region=SQUARE,
                             density={"gaussian": [{"weight": 1.0, "center": [0, 0], "scale": [5, 5]}]},
                             origin=(47.0, 8.0, 400.0), baseline=1000.0),
    "view_angle": ViewAngleConfig(boot_id=1, seq=1, t=1.0, drone_id=7, yaw=0.5),
    "cmd": Command(boot_id=1, seq=1, t=1.0, command_id=3, action="start", target=7),
}


@pytest.fixture(scope="module")
def doc() -> str:
    return DOC.read_text(encoding="utf-8")


def section(text: str, heading: str) -> str:
    """The text under the first line that starts with ``heading``, up to the next heading of its level or
    higher (fails if there is no such line)."""
    lines = text.splitlines()
    starts = [i for i, line in enumerate(lines) if line.startswith(heading)]
    assert starts, f"docs/mesh.md has no heading {heading!r}"
    level = len(heading) - len(heading.lstrip("#"))
    out = []
    for line in lines[starts[0] + 1:]:
        m = re.match(r"^(#+) ", line)
        if m and len(m.group(1)) <= level:
            break
        out.append(line)
    return "\n".join(out)


def first_table(text: str) -> list[list[str]]:
    """The cells of the first markdown table's body rows (header and separator dropped)."""
    rows: list[list[str]] = []
    started = False
    for line in text.splitlines():
        if line.startswith("|"):
            started = True
            rows.append([c.strip() for c in line.strip().strip("|").split(" | ")])
        elif started:
            break
    assert len(rows) > 2, "no table found"
    return rows[2:]


def first_column_names(text: str) -> set[str]:
    """Every `backticked` name in the first column of the first table."""
    return {name for row in first_table(text) for name in re.findall(r"`([^`]+)`", row[0])}


def heading_line(text: str, prefix: str) -> str:
    found = [line for line in text.splitlines() if line.startswith(prefix)]
    assert found, f"docs/mesh.md has no heading starting {prefix!r}"
    return found[0]


def test_every_kind_has_a_sample() -> None:
    assert set(SAMPLES) == set(KINDS)


def test_key_table_is_the_key_space(doc: str) -> None:
    swarm, did = "SWARM", 7
    built = [keys.state_key(swarm, did), keys.alive_key(swarm, did), keys.status_key(swarm, did),
             keys.ack_key(swarm, did), keys.density_key(swarm), keys.view_angle_key(swarm, did),
             keys.cmd_key(swarm, did), keys.cmd_key(swarm, keys.ALL), keys.states_key(swarm)]
    kinds = {keys.parse_key(k).kind for k in built}  # type: ignore[union-attr]
    assert kinds == {"state", "alive", "status", "ack", "density", "view_angle", "cmd", "states"}
    code = {k.replace(swarm, "<swarm>").replace(f"/{did}", "/<id>") for k in built}
    documented = {k for k in first_column_names(section(doc, "## Key space")) if k.startswith("ptzcov/")}
    assert documented == code
    for k in documented:  # and each documented key is one the parser accepts
        assert keys.parse_key(k.replace("<swarm>", swarm).replace("<id>", str(did))) is not None, k


def test_common_fields(doc: str) -> None:
    text = doc[doc.index("Common fields of every message"):]
    text = text[:text.index("### ")]
    assert first_column_names(text) == COMMON
    assert f"schema version, **{SCHEMA_VERSION}**" in text
    k_row = next(row for row in first_table(text) if row[0] == "`k`")
    assert set(re.findall(r"`([a-z_]+)`", k_row[2])) == set(KINDS)
    for msg in SAMPLES.values():
        assert set(msg.to_wire()) >= COMMON


@pytest.mark.parametrize("kind", sorted(KINDS))
def test_message_table_matches_the_wire(doc: str, kind: str) -> None:
    heading = heading_line(doc, f"### `{kind}` (")
    assert f"({KINDS[kind].__name__})" in heading
    assert f"cap {size_cap(kind)} B" in heading, f"{heading!r}: the cap is {size_cap(kind)} B"
    fields = set(SAMPLES[kind].to_wire()) - COMMON
    assert first_column_names(section(doc, heading)) == fields


def test_signed_envelope(doc: str) -> None:
    text = section(doc, "### Operator messages: a signed envelope")
    data = sign(SAMPLES["cmd"], keys.cmd_key("S", 7), Ed25519PrivateKey.generate())
    outer = msgpack.unpackb(data)
    assert f'"v": {outer["v"]}, "k": "{outer["k"]}"' in text
    for key in outer:
        assert f'"{key}":' in text, key
    assert f'b"{DOMAIN[:-1].decode()}\\x00"' in text


def test_state_batch(doc: str) -> None:
    batch = msgpack.unpackb(encode_batch([(7, b"x")]))
    text = section(doc, "### State batches")
    assert f'{{"v": {batch["v"]}, "kind": "{batch["kind"]}", "states": [[id, payload],' in text
    assert set(batch) == {"v", "kind", "states"}


def test_drop_reasons(doc: str) -> None:
    assert first_column_names(section(doc, "## Validation on receipt")) == set(REASONS)


def test_configuration_reference(doc: str) -> None:
    documented = first_column_names(section(doc, "## Configuration reference"))
    assert documented == {f.name for f in dataclasses.fields(MeshConfig)}
