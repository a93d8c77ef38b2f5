"""The operator client without a router (``mesh.operator.OperatorClient``): its epoch across restarts."""

from __future__ import annotations

from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey

from mesh.config import MeshConfig

SK = Ed25519PrivateKey.generate()


def test_operator_epoch_moves_forward_across_restarts(tmp_path: object) -> None:
    """A lone operator (peer, no endpoints) restarted with a state file never reuses an epoch."""
    from mesh.operator import OperatorClient

    cfg = MeshConfig(swarm="ep")
    state_file = f"{tmp_path}/op-state.json"
    with OperatorClient(cfg, SK, epoch=5, state_file=state_file) as op:
        assert op.epoch == 5
        v = op.set_view_angle(1, yaw=0.5)
        assert v.version == (5, 1) and op.set_view_angle(1).version == (5, 2)
    with OperatorClient(cfg, SK, state_file=state_file) as op2:
        assert op2.epoch >= 6
    with OperatorClient(cfg, SK, epoch=3, state_file=state_file) as op3:
        assert op3.epoch > op2.epoch  # a smaller requested epoch is raised above the saved one
