"""Small stand-ins for decoded pymavlink messages."""

from __future__ import annotations

from typing import Any


class FakeMsg:
    """A decoded message: type, source ids and fields."""

    def __init__(self, mtype: str, src_system: int = 1, src_component: int = 1, **fields: Any) -> None:
        self._type, self._sys, self._comp = mtype, src_system, src_component
        self.__dict__.update(fields)

    def get_type(self) -> str:
        return self._type

    def get_srcSystem(self) -> int:
        return self._sys

    def get_srcComponent(self) -> int:
        return self._comp
