"""The swarm's Zenoh access-control policy (for the router the drones and the operator connect to).

With mTLS every link has a certificate common name (CN); the policy gives

* everyone (with a valid swarm certificate): subscribe, query and receive on ``ptzcov/**``;
* the operator's CN: put on ``ptzcov/*/config/**`` and ``ptzcov/*/cmd/**``;
* ``drone-<k>``'s CN: put and its liveliness token on ``ptzcov/*/drone/<k>/**`` only, and serve
  (queryable + reply) ``config/**`` — what it serves is operator-signed, so it cannot forge it.

Everything else is denied. Enforced on the ingress of each link of the router, so it binds the
directly connected nodes (router + clients topology). In a multi-hop mesh of drone routers each
hop sees its neighbour, not the originator, as the subject: there the operator's signatures (and
mTLS) are what protect configuration and commands.

    python -m mesh.acl --drones 1-32 > acl.json     # then: python -m mesh.router --acl acl.json ...
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Iterable, Sequence
from typing import Any

READ = ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query", "query"]
DELIVER = ["put", "delete", "reply", "liveliness_token"]


def swarm_acl(drone_ids: Iterable[int], operator_cn: str = "operator", drone_cn: str = "drone-{id}",
              extra_readers: Sequence[str] = ()) -> dict[str, Any]:
    """The ``access_control`` object for a swarm. `drone_cn` is formatted with ``id``."""
    ids = sorted(set(drone_ids))
    rules: list[dict[str, Any]] = [
        {"id": "read", "permission": "allow", "flows": ["ingress", "egress"], "messages": READ,
         "key_exprs": ["ptzcov/**"]},
        {"id": "deliver", "permission": "allow", "flows": ["egress"], "messages": DELIVER,
         "key_exprs": ["ptzcov/**"]},
        {"id": "operator", "permission": "allow", "flows": ["ingress"],
         "messages": ["put", "delete", "declare_queryable", "reply"],
         "key_exprs": ["ptzcov/*/config/**", "ptzcov/*/cmd/**"]},
        {"id": "serve-config", "permission": "allow", "flows": ["ingress"],
         "messages": ["declare_queryable", "reply"], "key_exprs": ["ptzcov/*/config/**"]},
    ]
    subjects: list[dict[str, Any]] = [{"id": "anyone"},
                                      {"id": "operator", "cert_common_names": [operator_cn]}]
    policies: list[dict[str, Any]] = [
        {"rules": ["read", "deliver"], "subjects": ["anyone"]},
        {"rules": ["operator"], "subjects": ["operator"]},
    ]
    for d in ids:
        rules.append({"id": f"drone-{d}", "permission": "allow", "flows": ["ingress"],
                      "messages": ["put", "delete", "liveliness_token"],
                      "key_exprs": [f"ptzcov/*/drone/{d}/**"]})
        subjects.append({"id": f"drone-{d}", "cert_common_names": [drone_cn.format(id=d)]})
        policies.append({"rules": [f"drone-{d}", "serve-config"], "subjects": [f"drone-{d}"]})
    for i, cn in enumerate(extra_readers):
        subjects.append({"id": f"reader-{i}", "cert_common_names": [cn]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}


def parse_ids(spec: str) -> list[int]:
    """ "1-4,7" -> [1, 2, 3, 4, 7]."""
    out: list[int] = []
    for part in spec.split(","):
        a, _, b = part.partition("-")
        out.extend(range(int(a), int(b or a) + 1))
    return out


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m mesh.acl", description="print the swarm's Zenoh ACL (JSON)")
    p.add_argument("--drones", required=True, help='ids, e.g. "1-32" or "1,2,5"')
    p.add_argument("--operator-cn", default="operator")
    p.add_argument("--drone-cn", default="drone-{id}")
    a = p.parse_args(argv)
    print(json.dumps(swarm_acl(parse_ids(a.drones), a.operator_cn, a.drone_cn), indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
