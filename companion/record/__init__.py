"""Flight records: one JSON line per control tick (``format``), written by the companion, read by
``ptzcov plot RUN`` (``plot_cli``). The format is documented in ``docs/sim.md`` ("Flight records")."""
