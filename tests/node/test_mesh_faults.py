"""The test-only mesh fault injection (``companion.node.mesh_faults``) and its configuration keys."""

from __future__ import annotations

import time

import pytest

from companion.node.config import parse_config
from companion.node.mesh_faults import LossyPublisher
from tests.node.helpers import good_config


class _Sink:
    def __init__(self) -> None:
        self.got: list[tuple[float, bytes]] = []

    def put(self, data: bytes) -> None:
        self.got.append((time.monotonic(), data))


def test_lossy_publisher_drops_its_share_and_delays_the_rest_in_order() -> None:
    sink = _Sink()
    lossy = LossyPublisher(sink, 30.0, 0.0, seed=1)
    for k in range(2000):
        lossy.put(bytes([k % 256]))
    assert 0.25 < lossy.dropped / 2000 < 0.35 and len(sink.got) == 2000 - lossy.dropped
    late = _Sink()
    lossy = LossyPublisher(late, 0.0, 0.2)
    sent = time.monotonic()
    for k in range(5):
        lossy.put(bytes([k]))
    deadline = time.monotonic() + 5.0
    while len(late.got) < 5 and time.monotonic() < deadline:
        time.sleep(0.02)
    lossy.close()
    assert [d for _, d in late.got] == [bytes([k]) for k in range(5)]
    assert min(t for t, _ in late.got) - sent >= 0.19


def test_the_sim_config_keys_for_mesh_faults_are_checked() -> None:
    from companion.node.config import ConfigError

    cfg = parse_config(good_config(sim={"mesh_loss_pct": 20.0, "mesh_latency_ms": 100.0}), "d.toml")
    assert (cfg.mesh_loss_pct, cfg.mesh_latency_ms) == (20.0, 100.0)
    with pytest.raises(ConfigError, match=r"sim\.mesh_loss_pct"):
        parse_config(good_config(sim={"mesh_loss_pct": 120.0}), "d.toml")
