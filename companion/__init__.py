"""ptz-coverage: the per-drone companion application and its pure coverage engine."""
