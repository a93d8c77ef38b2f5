"""The per-drone companion process (``ptzcov companion --config FILE``).

Modules: ``config`` (the TOML file), ``clock`` (scaled and virtual clocks), ``loop`` (fixed-rate loop),
``states`` (the flight state machine), ``tick`` (one control tick: read-back -> controller -> targets),
``app`` (the asyncio application joining vehicle link, gimbal, camera, mesh, record), ``logs``
(structured logs), ``cli`` (the click command).
"""
