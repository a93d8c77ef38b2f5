"""Zenoh mesh: session set-up, key space, message schema and validation, neighbour table, operator config.

Public API (stable; see docs/mesh.md for the wire protocol):

* ``MeshConfig``, ``TlsConfig``, ``open_session``            — ``mesh.config``
* ``DroneState``, ``DroneStatus``, ``DensityConfig``, ``ViewAngleConfig``, ``Command``, ``Ack``,
  ``CameraSpec``, ``Limits``, ``InvalidMessage``, ``encode``, ``decode``  — ``mesh.messages``
* ``sign``, ``verify``, ``load_private_key``, ``load_public_key``, ``generate_keypair`` — ``mesh.signing``
* ``DropCounters``, ``SequenceTracker``                    — ``mesh.validate``
* ``NeighbourTable``, ``Neighbour``                        — ``mesh.neighbours``
* ``DroneMeshNode``                                        — ``mesh.node``  (a companion process)
* ``OperatorClient``, ``CommandResult``, ``DroneView``     — ``mesh.operator`` (the operator CLI)
* events: ``ConfigChanged``, ``ViewAngleChanged``, ``CommandReceived``, ``NeighbourAlive``,
  ``StateReceived``; sinks ``QueueSink``, ``AsyncioSink`` — ``mesh.events``
* ``python -m mesh.router --listen tcp/127.0.0.1:7447``     — a Zenoh router in a Python process
* ``python -m mesh.signing keygen --out operator``          — the operator's Ed25519 key pair

mesh imports nothing else of ours (docs/architecture.md, "Layer rules").
"""

from __future__ import annotations

from mesh import keys
from mesh.config import MeshConfig, TlsConfig, open_session
from mesh.events import (
    AsyncioSink,
    CommandReceived,
    ConfigChanged,
    NeighbourAlive,
    QueueSink,
    StateReceived,
    ViewAngleChanged,
)
from mesh.messages import (
    Ack,
    CameraSpec,
    Command,
    DensityConfig,
    DroneState,
    DroneStatus,
    InvalidMessage,
    Limits,
    ViewAngleConfig,
    decode,
    encode,
)
from mesh.neighbours import Neighbour, NeighbourTable
from mesh.node import DroneMeshNode
from mesh.operator import CommandResult, DroneView, OperatorClient
from mesh.signing import generate_keypair, load_private_key, load_public_key, sign, verify
from mesh.validate import DropCounters, SequenceTracker

__all__ = [
    "Ack",
    "AsyncioSink",
    "CameraSpec",
    "Command",
    "CommandReceived",
    "CommandResult",
    "ConfigChanged",
    "DensityConfig",
    "DroneMeshNode",
    "DroneState",
    "DroneStatus",
    "DroneView",
    "DropCounters",
    "InvalidMessage",
    "Limits",
    "MeshConfig",
    "Neighbour",
    "NeighbourAlive",
    "NeighbourTable",
    "OperatorClient",
    "QueueSink",
    "SequenceTracker",
    "StateReceived",
    "TlsConfig",
    "ViewAngleChanged",
    "ViewAngleConfig",
    "decode",
    "encode",
    "generate_keypair",
    "keys",
    "load_private_key",
    "load_public_key",
    "open_session",
    "sign",
    "verify",
]
