"""The operator's side of the swarm: ``ptzcov density``, ``view-angle``, ``start|hold|land|rtl``, ``status``.

- ``connect``  — where the mesh is and who the operator is (command line, environment, operator TOML)
- ``document`` — a density file checked with the coverage engine and turned into what goes on the mesh
- ``watch``    — a live view of every drone's state and status
- ``tables``   — rich tables for acks, status and configuration
- ``render``   — the density configuration as a PNG
- ``cli``      — the click commands (registered in ``companion.cli``)

docs/operator.md is the user's guide.
"""

from __future__ import annotations
