"""Mesh configuration (``mesh.config.MeshConfig``): from a dict, to Zenoh's."""

from __future__ import annotations

import pytest

from mesh.config import MeshConfig


def test_mesh_config_from_dict_and_zenoh() -> None:
    cfg = MeshConfig.from_dict({"swarm": "alpha", "mode": "client", "connect": ["tcp/127.0.0.1:7447"],
                                "lease_ms": 2000, "tls": {"ca": "ca.pem", "cert": "c.pem", "key": "k.pem"}})
    s = cfg.zenoh_settings()
    assert s["scouting/multicast/enabled"] is False
    assert s["transport/link/tls"]["enable_mtls"] is True
    assert s["transport/link/tx/lease"] == 2000
    assert MeshConfig.from_dict(cfg.to_dict()) == cfg
    cfg.replace(tls=None).to_zenoh_config()
    with pytest.raises(ValueError, match="unknown"):
        MeshConfig.from_dict({"swarm": "a", "bogus": 1})
    with pytest.raises(ValueError):
        MeshConfig(swarm="a/b")
