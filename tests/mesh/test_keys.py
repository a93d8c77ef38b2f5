"""The key space (``mesh.keys``): keys round trip, foreign keys refused, the parse cache."""

from __future__ import annotations

import pytest

from mesh import keys


def test_keys_round_trip_and_refuse() -> None:
    assert keys.parse_key(keys.state_key("a-1", 7)) == keys.ParsedKey("a-1", "state", 7)
    assert keys.parse_key(keys.view_angle_key("a", 3)) == keys.ParsedKey("a", "view_angle", 3)
    assert keys.parse_key(keys.cmd_key("a", "all")) == keys.ParsedKey("a", "cmd", None)
    for bad in ("ptzcov/a/drone/0/state", "ptzcov/a/drone/99999/state", "ptzcov/a b/drone/1/state",
                "ptzcov/a/drone/1/state/x", "other/a/drone/1/state", "ptzcov/a/drone/01/state"):
        assert keys.parse_key(bad) is None, bad
    with pytest.raises(ValueError):
        keys.state_key("bad/swarm", 1)


def test_parse_key_cache_returns_the_same_answers() -> None:
    long_key = "ptzcov/" + "a" * 32 + "/drone/1/state" + "/x" * 40
    for _ in range(2):
        assert keys.parse_key("ptzcov/alpha/drone/7/state") == keys.ParsedKey("alpha", "state", 7)
        assert keys.parse_key("ptzcov/alpha/drone/0/state") is None
        assert keys.parse_key(long_key) is None
    assert len(long_key) > keys.MAX_CACHED_KEY
