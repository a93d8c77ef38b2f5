"""Exit codes of the operator commands (docs/operator.md) and the error that carries one."""

from __future__ import annotations

EXIT_OK = 0
EXIT_REFUSED = 1  # a drone answered and refused (or did not adopt the configuration)
EXIT_INPUT = 2  # bad command line, configuration, key or density file: nothing was sent
EXIT_TIMEOUT = 3  # an addressed drone did not answer in time, or no drone is on the mesh
EXIT_MESH = 4  # the mesh could not be reached


class OperatorError(Exception):
    """A failure to report to the operator as one line, with the process exit code."""

    def __init__(self, message: str, exit_code: int = EXIT_INPUT) -> None:
        super().__init__(message)
        self.message = message
        self.exit_code = exit_code
