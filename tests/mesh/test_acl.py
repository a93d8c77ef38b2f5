"""The router's access-control policy (``mesh.acl``)."""

from __future__ import annotations


def test_acl_policy_shape() -> None:
    from mesh.acl import parse_ids, swarm_acl

    assert parse_ids("1-3,7") == [1, 2, 3, 7]
    acl = swarm_acl([1, 2])
    assert acl["default_permission"] == "deny"
    by_id = {r["id"]: r for r in acl["rules"]}
    assert by_id["drone-2"]["key_exprs"] == ["ptzcov/*/drone/2/**"]
    assert "put" not in by_id["serve-config"]["messages"]
    assert {"rules": ["operator"], "subjects": ["operator"]} in acl["policies"]
