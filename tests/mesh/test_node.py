"""The drone's mesh node without a network (``mesh.node.DroneMeshNode``): configurations held, refresh
periods, the state buffer of a governed companion."""

from __future__ import annotations

from typing import Any

import pytest
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey

from mesh import keys
from mesh.config import MeshConfig
from mesh.messages import ViewAngleConfig
from mesh.signing import sign

SK = Ed25519PrivateKey.generate()


PK = SK.public_key()


def test_a_configuration_held_byte_for_byte_is_not_verified_again(monkeypatch: pytest.MonkeyPatch) -> None:
    """Every holder answers the periodic refresh query with what it holds: the bytes already held are
    not verified again (a signature check each, per holder, per refresh), anything else still is."""
    from mesh import node as node_module
    from mesh.node import DroneMeshNode

    n = DroneMeshNode(MeshConfig(swarm="s"), 1, origin=(0.0, 0.0, 0.0), operator_keys=[PK])
    monkeypatch.setattr(n, "now", lambda: 2e9)
    calls = []
    real_verify = node_module.verify
    def counting_verify(*a: Any, **k: Any) -> Any:
        calls.append(1)
        return real_verify(*a, **k)

    monkeypatch.setattr(node_module, "verify", counting_verify)
    key = keys.view_angle_key("s", 1)
    first = sign(ViewAngleConfig(boot_id=1, seq=1, t=1e9, drone_id=1, yaw=1.0), key, SK)
    assert n.offer_config(key, first) is None and len(calls) == 1
    assert n.offer_config(key, first) == "duplicate" and len(calls) == 1
    tampered = first[:-1] + bytes([first[-1] ^ 1])
    assert n.offer_config(key, tampered) == "bad_signature" and len(calls) == 2
    newer = sign(ViewAngleConfig(boot_id=1, seq=2, t=1e9, drone_id=1, yaw=2.0), key, SK)
    assert n.offer_config(key, newer) is None and len(calls) == 3
    assert n.offer_config(key, first) == "stale_version" and len(calls) == 4  # no longer what is held


def test_configuration_refreshes_of_drones_started_together_do_not_fall_in_step() -> None:
    """Each refresh query is answered by every holder: in-step refreshes would be N² replies at once."""
    from mesh.node import DroneMeshNode

    nodes = [DroneMeshNode(MeshConfig(swarm="s"), i, origin=(0.0, 0.0, 0.0), config_refresh_s=30.0)
             for i in range(1, 9)]
    delays = [n.refresh_delay_s() for n in nodes]
    assert all(15.0 <= d < 45.0 for d in delays)
    assert max(delays) - min(delays) > 5.0  # spread (8 draws all within 5 s: probability < 1e-4)
    again = nodes[0].refresh_delay_s()
    assert 15.0 <= again < 45.0 and again != delays[0]  # and a node does not repeat one period


def test_a_governed_companion_holds_as_many_more_states_between_drains_as_its_loop_may_slow() -> None:
    from mesh.node import DroneMeshNode

    cfg = MeshConfig(swarm="alpha")
    plain = DroneMeshNode(cfg, 1, origin=(47.0, 8.0, 400.0), poll_states=True)
    slowed = DroneMeshNode(cfg, 1, origin=(47.0, 8.0, 400.0), poll_states=True, drain_slowdown=5)
    assert plain.state_buffer == 8 * cfg.max_neighbours
    assert slowed.state_buffer == 5 * plain.state_buffer
    batched = DroneMeshNode(cfg.replace(state_batches=True), 1, origin=(47.0, 8.0, 400.0), poll_states=True,
                            drain_slowdown=5)
    assert batched.state_buffer == 16  # 1.6 s of batches: more than the slowest governed tick
