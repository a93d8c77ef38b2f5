"""``wait_until``: the one bounded poll of the test suite."""

from __future__ import annotations

import inspect
import time
from collections.abc import Callable
from typing import TypeVar

T = TypeVar("T")


def describe(predicate: Callable[[], object]) -> str:
    """What ``predicate`` awaits, for a timeout's message: its source line (a lambda's), else its name."""
    try:
        src = inspect.getsource(predicate).strip()
    except (OSError, TypeError):
        src = ""
    if src and "lambda" in src:
        return _expression(src[src.index("lambda"):])[:300]
    return getattr(predicate, "__qualname__", repr(predicate))


def _expression(text: str) -> str:
    """``text`` up to the end of its first expression: a top-level comma or an unmatched closing bracket
    (a lambda's source line goes on with the call's other arguments)."""
    depth, quote = 0, ""
    for k, ch in enumerate(text):
        if quote:
            if ch == quote:
                quote = ""
        elif ch in "'\"":
            quote = ch
        elif ch in "([{":
            depth += 1
        elif ch in ")]}":
            depth -= 1
            if depth < 0:
                return text[:k].strip()
        elif ch == "," and depth == 0:
            return text[:k].strip()
    return text.strip()


def wait_until(predicate: Callable[[], T], timeout_s: float, interval_s: float = 0.05,
               message: str | Callable[[], object] | None = None) -> T:
    """Poll ``predicate()`` every ``interval_s`` until it returns something truthy, and return that; after
    ``timeout_s`` (wall clock) raise an ``AssertionError`` naming what was awaited and the predicate's last
    value. What was awaited: ``message`` if a string, else the predicate's source (a lambda's) followed
    by what ``message()`` says at the time of the failure (details: a log tail, a counter)."""
    deadline = time.monotonic() + timeout_s
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() >= deadline:
            break
        time.sleep(max(0.0, min(interval_s, deadline - time.monotonic())))
    what = message if isinstance(message, str) else describe(predicate)
    if callable(message):
        what = f"{what}: {message()}"
    raise AssertionError(f"timed out after {timeout_s:g} s waiting for {what} (last value {value!r})")
