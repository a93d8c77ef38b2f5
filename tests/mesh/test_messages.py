"""Message schema: round trips, validation reasons, and a fuzzed decoder."""

from __future__ import annotations

import math

import msgpack
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mesh.messages import (
    REASONS,
    Ack,
    Command,
    DensityConfig,
    DroneState,
    DroneStatus,
    InvalidMessage,
    ViewAngleConfig,
    decode,
    encode,
    from_map,
)
from tests.mesh.helpers import ORIGIN, square, state


def density(**kw: object) -> DensityConfig:
    d: dict[str, object] = dict(boot_id=5, seq=2, t=1.0e9, region=square(0, 0, 200),
                                density={"gaussian": [{"weight": 1.0, "center": [0, 20], "scale": [20, 40]}]},
                                origin=ORIGIN, baseline=1000.0, aoi_threshold=0.37, target_coverage=0.93)
    d.update(kw)
    return DensityConfig(**d)  # type: ignore[arg-type]


def test_state_round_trip_and_size() -> None:
    s = state(drone_id=3, seq=9, x=12.5, vx=-1.0)
    data = encode(s)
    assert len(data) < 400
    assert decode(data, expect_kind="state") == s


def test_status_ack_round_trip() -> None:
    s = DroneStatus(drone_id=2, boot_id=1, seq=4, t=1e9, mode="coverage", cost_share=0.3, gradient_norm=2.0,
                    link={"neighbours": 3, "mavlink_age_s": 0.1}, config_version=(5, 7), drops=2)
    assert decode(encode(s), expect_kind="status") == s
    a = Ack(drone_id=2, boot_id=1, seq=5, t=1e9, command_id=11, accepted=False, detail="not armed")
    assert decode(encode(a), expect_kind="ack") == a


def test_operator_messages_round_trip_through_map() -> None:
    for m in (density(), ViewAngleConfig(boot_id=1, seq=2, t=1e9, drone_id=4, yaw=1.0),
              Command(boot_id=1, seq=3, t=1e9, command_id=1, action="land", target="all")):
        assert from_map(msgpack.unpackb(msgpack.packb(m.to_wire()))) == m


@pytest.mark.parametrize(("change", "reason"), [
    ({"x": math.nan}, "non_finite"),
    ({"z": math.inf}, "non_finite"),
    ({"x": 1e9}, "out_of_range"),
    ({"tilt": 4.0}, "out_of_range"),
    ({"focal_mm": 0.0}, "out_of_range"),
    ({"speed_limit_m_s": -1.0}, "out_of_range"),
    ({"footprint": ((0, 0), (1, 1), (1, 0), (0, 1))}, "bad_polygon"),  # bow tie
    ({"footprint": ((0, 0), (1, 1))}, "bad_polygon"),
    ({"footprint": ((0, 0), (1, 1), (2, 2))}, "bad_polygon"),  # zero area
    ({"footprint": square(0, 0, 40_000)}, "bad_polygon"),  # too large
    ({"footprint": tuple((math.cos(a / 10), math.sin(a / 10)) for a in range(100))}, "bad_polygon"),
    ({"seq": -1}, "out_of_range"),
    ({"x": True}, "malformed"),
])
def test_state_validation_reasons(change: dict[str, object], reason: str) -> None:
    with pytest.raises(InvalidMessage) as ei:
        state(**change)  # type: ignore[arg-type]
    assert ei.value.reason == reason
    # The same value arriving from the wire is refused with the same reason.
    wire = state().to_wire()
    key = {"x": "pos", "z": "pos", "tilt": "att", "focal_mm": "f", "speed_limit_m_s": "vmax",
           "footprint": "fp", "seq": "seq"}[next(iter(change))]
    val = next(iter(change.values()))
    if key == "pos":
        wire["pos"][0 if "x" in change else 2] = val
    elif key == "att":
        wire["att"][2] = val
    elif key == "fp":
        wire["fp"] = [list(p) for p in val]  # type: ignore[attr-defined]
    else:
        wire[key] = val
    with pytest.raises(InvalidMessage) as ei2:
        decode(msgpack.packb(wire), expect_kind="state")
    assert ei2.value.reason == reason


def test_decode_refusals() -> None:
    good = state().to_wire()
    cases = [
        (b"\xc1", "malformed"),
        (msgpack.packb([1, 2]), "malformed"),
        (msgpack.packb({**good, "v": 2}), "schema_version"),
        (msgpack.packb({**good, "k": "status"}), "unknown_kind"),
        (msgpack.packb({k: v for k, v in good.items() if k != "fp"}), "malformed"),
        (b"\x00" * 5000, "too_large"),
    ]
    for data, reason in cases:
        with pytest.raises(InvalidMessage) as ei:
            decode(data, expect_kind="state")
        assert ei.value.reason == reason, data[:20]
        assert ei.value.reason in REASONS


def test_density_validation() -> None:
    with pytest.raises(InvalidMessage, match="exactly one"):
        density(gsd_cm=2.0)
    with pytest.raises(InvalidMessage) as ei:
        density(density={"gaussian": [{"weight": math.nan}]})
    assert ei.value.reason == "non_finite"
    deep: dict[str, object] = {}
    d = deep
    for _ in range(20):
        d["a"] = {}
        d = d["a"]  # type: ignore[assignment]
    with pytest.raises(InvalidMessage) as ei:
        density(density=deep)
    assert ei.value.reason == "too_large"
    with pytest.raises(InvalidMessage):
        density(density={"list": list(range(5000))})  # too many values
    with pytest.raises(InvalidMessage) as ei:
        encode(density(density={f"k{i}": "x" * 250 for i in range(200)}))  # over the 32 KiB cap
    assert ei.value.reason == "too_large"
    with pytest.raises(InvalidMessage):
        density(origin=(95.0, 0.0, 0.0))
    assert density(baseline=None, gsd_cm=2.0).gsd_cm == 2.0


def test_command_and_view_angle_validation() -> None:
    with pytest.raises(InvalidMessage):
        Command(boot_id=1, seq=1, t=1e9, command_id=1, action="selfdestruct", target="all")
    with pytest.raises(InvalidMessage):
        Command(boot_id=1, seq=1, t=1e9, command_id=1, action="land", target=0)
    v = ViewAngleConfig(boot_id=1, seq=1, t=1e9, drone_id=2)
    assert v.cleared
    with pytest.raises(InvalidMessage):
        ViewAngleConfig(boot_id=1, seq=1, t=1e9, drone_id=2, pan=math.nan)


finite = st.floats(allow_nan=True, allow_infinity=True)
scalars = (st.none() | st.booleans() | st.integers(-(2**63), 2**64 - 1) | finite | st.text(max_size=5)
           | st.binary(max_size=5))
json_like = st.recursive(scalars,
                         lambda c: st.lists(c, max_size=4)
                         | st.dictionaries(st.text(max_size=4), c, max_size=4),
                         max_leaves=20)


@settings(max_examples=400, deadline=None)
@given(st.binary(max_size=600))
def test_decoder_never_raises_anything_but_invalid_on_bytes(data: bytes) -> None:
    for kind in ("state", "status", "ack"):
        try:
            decode(data, expect_kind=kind)
        except InvalidMessage as e:
            assert e.reason in REASONS


@settings(max_examples=300, deadline=None)
@given(st.sampled_from(list(state().to_wire())), json_like)
def test_any_field_replaced_is_valid_or_refused(field: str, value: object) -> None:
    wire = state().to_wire()
    wire[field] = value
    try:
        msg = decode(msgpack.packb(wire, use_bin_type=True), expect_kind="state")
    except InvalidMessage as e:
        assert e.reason in REASONS
        return
    # Accepted: every number in it is finite and the footprint is a valid polygon.
    assert isinstance(msg, DroneState)
    assert all(math.isfinite(v) for v in (msg.x, msg.y, msg.z, msg.yaw, msg.pan, msg.tilt, msg.focal_mm))
    assert len(msg.footprint) >= 3


@settings(max_examples=200, deadline=None)
@given(st.floats(-1e5, 1e5), st.floats(-1e5, 1e5), st.floats(0.5, 1000), st.integers(0, 2**63 - 1))
def test_valid_states_round_trip(x: float, y: float, half: float, seq: int) -> None:
    s = state(x=x, y=y, seq=seq, footprint=square(min(max(x, -9e4), 9e4), min(max(y, -9e4), 9e4), half))
    assert decode(encode(s), expect_kind="state") == s


grid_pt = st.tuples(st.integers(-3, 3).map(float), st.integers(-3, 3).map(float))


@settings(max_examples=400, deadline=None)
@given(st.lists(grid_pt, min_size=3, max_size=6))
def test_fast_polygon_check_agrees_with_shapely(pts: list[tuple[float, float]]) -> None:
    """On a small integer grid (many collinear and touching cases) the fast path and shapely agree,
    except that the fast path also refuses repeated consecutive vertices."""
    from shapely.geometry import Polygon

    from mesh.messages import simple_polygon

    poly = Polygon(pts)
    expected = poly.is_valid and poly.area > 0
    repeated = any(pts[i] == pts[(i + 1) % len(pts)] for i in range(len(pts)))
    if repeated:
        assert not simple_polygon(pts)
    else:
        assert simple_polygon(pts) == expected, pts


@settings(max_examples=400, deadline=None)
@given(st.lists(grid_pt, min_size=3, max_size=8))
def test_convex_fast_path_only_says_yes_to_valid_rings(pts: list[tuple[float, float]]) -> None:
    """``strictly_convex`` (the receive path's O(n) shortcut) never accepts what shapely would refuse, and
    it accepts every strictly convex ring in either orientation."""
    from shapely.geometry import Polygon

    from mesh.messages import strictly_convex

    poly = Polygon(pts)
    if strictly_convex(pts):
        assert poly.is_valid and poly.area > 0, pts
    hull = poly.convex_hull
    if hull.geom_type == "Polygon" and hull.area > 0:
        ring = [(float(x), float(y)) for x, y in list(hull.exterior.coords)[:-1]]
        assert strictly_convex(ring) and strictly_convex(ring[::-1]), ring


def test_star_and_concave_rings_take_the_full_check() -> None:
    """A pentagram turns the same way at every vertex but winds twice: not convex, and refused as not
    simple; an L-shape is not convex but simple, and accepted."""
    import math as m

    from mesh.messages import strictly_convex

    star = [(10 * m.cos(2 * m.pi * k * 2 / 5), 10 * m.sin(2 * m.pi * k * 2 / 5)) for k in range(5)]
    assert not strictly_convex(star)
    with pytest.raises(InvalidMessage) as e:
        decode(_wire_with_footprint(star), expect_kind="state")
    assert e.value.reason == "bad_polygon"
    ell = [(0.0, 0.0), (20.0, 0.0), (20.0, 10.0), (10.0, 10.0), (10.0, 20.0), (0.0, 20.0)]
    assert not strictly_convex(ell)
    msg = decode(_wire_with_footprint(ell), expect_kind="state")
    assert isinstance(msg, DroneState) and msg.footprint == tuple(ell)


def _wire_with_footprint(fp: list[tuple[float, float]]) -> bytes:
    wire = state(4).to_wire()
    wire["fp"] = [list(p) for p in fp]
    return msgpack.packb(wire)
