"""``python -m sitl_mock``: the same as ``ptzcov sitl``."""

from __future__ import annotations

from .cli import sitl

if __name__ == "__main__":
    sitl(prog_name="python -m sitl_mock")
