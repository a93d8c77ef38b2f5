"""Structured logs: one JSON object per line on stderr (``ts``, ``level``, ``logger``, ``drone``, ``msg`` and
any ``extra`` fields), or plain text for a person at a terminal."""

from __future__ import annotations

import json
import logging
import sys
import time
from typing import Any

_STANDARD = set(vars(logging.makeLogRecord({}))) | {"message", "asctime"}


class JsonFormatter(logging.Formatter):
    """Formats a record as one JSON line; extra attributes become fields."""

    def __init__(self, drone_id: int) -> None:
        super().__init__()
        self.drone_id = drone_id

    def format(self, record: logging.LogRecord) -> str:
        out: dict[str, Any] = {
            "ts": round(time.time(), 3), "level": record.levelname, "logger": record.name,
            "drone": self.drone_id, "msg": record.getMessage(),
        }
        for k, v in vars(record).items():
            if k not in _STANDARD and not k.startswith("_"):
                out[k] = v if isinstance(v, int | float | str | bool | type(None) | list | dict) else str(v)
        if record.exc_info:
            out["exc"] = self.formatException(record.exc_info)
        return json.dumps(out, default=str)


def setup_logging(drone_id: int, level: str = "INFO", fmt: str = "json") -> None:
    """Route every logger to stderr in the chosen format."""
    handler = logging.StreamHandler(sys.stderr)
    if fmt == "json":
        handler.setFormatter(JsonFormatter(drone_id))
    else:
        handler.setFormatter(logging.Formatter(f"%(asctime)s drone {drone_id} %(levelname)s %(name)s: %(message)s"))
    root = logging.getLogger()
    root.handlers[:] = [handler]
    root.setLevel(level)
