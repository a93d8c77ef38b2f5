"""The one error type of the coverage engine's inputs."""

from __future__ import annotations


class InputError(ValueError):
    """A scenario, density or configuration input that cannot be used.

    The message names the file and the key (``file.toml: drone[2].focal_mm: must be positive``), so a
    person can fix it without reading code. Loading is all-or-nothing: when this is raised, nothing of
    the input has been applied anywhere.
    """

    def __init__(self, source: str, key: str, message: str) -> None:
        self.source = source
        self.key = key
        self.message = message
        where = f"{source}: {key}" if key else source
        super().__init__(f"{where}: {message}")


class ScenarioError(InputError):
    """A scenario file (or companion configuration) is invalid."""


class DensityError(InputError):
    """A density map is invalid."""
