"""Strict reading of TOML/JSON tables: every key known, every value of the right type and range.

Readers raise the caller's :class:`~companion.coverage.errors.InputError` subclass naming the file and
the dotted key. ``Fields`` remembers which keys were read so ``done()`` can refuse unknown ones.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from companion.coverage.errors import InputError

_MISSING = object()


class Fields:
    """A view of one table that reads typed values and then refuses keys nobody asked for."""

    def __init__(
        self, table: Any, source: str, path: str, error: type[InputError] = InputError
    ) -> None:
        if not isinstance(table, Mapping):
            raise error(source, path, f"must be a table, got {type(table).__name__}")
        self.table = table
        self.source = source
        self.path = path
        self.error = error
        self._seen: set[str] = set()

    def key(self, name: str) -> str:
        return f"{self.path}.{name}" if self.path else name

    def fail(self, name: str, message: str) -> InputError:
        return self.error(self.source, self.key(name), message)

    def has(self, name: str) -> bool:
        return name in self.table

    def raw(self, name: str, default: Any = _MISSING) -> Any:
        self._seen.add(name)
        if name not in self.table:
            if default is _MISSING:
                raise self.fail(name, "is required")
            return default
        return self.table[name]

    def number(
        self,
        name: str,
        default: Any = _MISSING,
        *,
        minimum: float | None = None,
        maximum: float | None = None,
        positive: bool = False,
    ) -> Any:
        value = self.raw(name, default)
        if value is default and default is not _MISSING:
            return value
        return check_number(value, self.fail, name, minimum=minimum, maximum=maximum, positive=positive)

    def integer(self, name: str, default: Any = _MISSING, *, minimum: int | None = None) -> Any:
        value = self.raw(name, default)
        if value is default and default is not _MISSING:
            return value
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(name, f"must be an integer, got {value!r}")
        if minimum is not None and value < minimum:
            raise self.fail(name, f"must be at least {minimum}, got {value}")
        return value

    def string(self, name: str, default: Any = _MISSING, *, choices: tuple[str, ...] = ()) -> Any:
        value = self.raw(name, default)
        if value is default and default is not _MISSING:
            return value
        if not isinstance(value, str):
            raise self.fail(name, f"must be a string, got {value!r}")
        if choices and value not in choices:
            raise self.fail(name, f"must be one of {', '.join(choices)}, got {value!r}")
        return value

    def pair(self, name: str, default: Any = _MISSING, *, ordered: bool = False) -> Any:
        value = self.raw(name, default)
        if value is default and default is not _MISSING:
            return value
        if not isinstance(value, list | tuple) or len(value) != 2:
            raise self.fail(name, f"must be a pair [a, b], got {value!r}")
        a = check_number(value[0], self.fail, name)
        b = check_number(value[1], self.fail, name)
        if ordered and not a < b:
            raise self.fail(name, f"must be [low, high] with low < high, got {value!r}")
        return (a, b)

    def sub(self, name: str, optional: bool = True) -> Fields | None:
        value = self.raw(name, None if optional else _MISSING)
        if value is None:
            return None
        return Fields(value, self.source, self.key(name), self.error)

    def done(self) -> None:
        unknown = sorted(set(self.table) - self._seen)
        if unknown:
            also = f" (also: {', '.join(unknown[1:])})" if unknown[1:] else ""
            raise self.fail(unknown[0], "is not a known key" + also)


def check_number(
    value: Any,
    fail: Any,
    name: str,
    *,
    minimum: float | None = None,
    maximum: float | None = None,
    positive: bool = False,
) -> float:
    """A finite float within range, or ``fail(name, message)`` raised."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise fail(name, f"must be a number, got {value!r}")
    number = float(value)
    if not math.isfinite(number):
        raise fail(name, f"must be finite, got {value!r}")
    if positive and number <= 0:
        raise fail(name, f"must be positive, got {value!r}")
    if minimum is not None and number < minimum:
        raise fail(name, f"must be at least {minimum}, got {value!r}")
    if maximum is not None and number > maximum:
        raise fail(name, f"must be at most {maximum}, got {value!r}")
    return number
