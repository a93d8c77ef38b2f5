"""The ``ptzcov`` command line: one entry point, a sub-command per job (docs/cli.md).

Sub-commands live next to the code they drive and are imported only when used, so ``ptzcov --help``
stays fast and a missing optional piece cannot break unrelated commands.
"""

from __future__ import annotations

import importlib
from typing import Any

import click

# name -> (module, attribute, one-line help)
_COMMANDS: dict[str, tuple[str, str, str]] = {
    "eval": ("companion.eval_cli", "eval_command", "Cost, gradients, footprints and coverage of a scenario."),
    "sitl": ("sitl_mock.cli", "sitl", "The MAVLink vehicle model: N PX4 or ArduPilot vehicles."),
    "sim": ("companion.sim_cli", "sim_command", "The whole swarm on this machine (or --kinematic, in-process)."),
    "companion": ("companion.node.cli", "companion_command", "One drone's companion process (the onboard app)."),
    "plot": ("companion.record.plot_cli", "plot_command", "Figures from a recorded run."),
    "density": ("companion.operator.cli", "density_group", "Publish or render the swarm's density map."),
    "view-angle": ("companion.operator.cli", "view_angle_group", "Set or clear desired view angles (eq. 27)."),
    "start": ("companion.operator.cli", "start_command", "Operator: start covering (drones acknowledge)."),
    "hold": ("companion.operator.cli", "hold_command", "Operator: hold position."),
    "land": ("companion.operator.cli", "land_command", "Operator: land, staggered in altitude."),
    "rtl": ("companion.operator.cli", "rtl_command", "Operator: return to launch, staggered in altitude."),
    "status": ("companion.operator.cli", "status_command", "Live table of every drone's state and health."),
}


class _LazyGroup(click.Group):
    def list_commands(self, ctx: click.Context) -> list[str]:
        return sorted(_COMMANDS)

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        if cmd_name not in _COMMANDS:
            return None
        module_name, attr, _ = _COMMANDS[cmd_name]
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            if exc.name is None or not module_name.startswith(exc.name):
                raise
            message = f"'ptzcov {cmd_name}' is not available in this build ({module_name} missing)"
            raise click.UsageError(message) from None
        command: Any = getattr(module, attr)
        return command

    def format_commands(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        rows = [(name, _COMMANDS[name][2]) for name in self.list_commands(ctx)]
        with formatter.section("Commands"):
            formatter.write_dl(rows)


@click.group(cls=_LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="ptz-coverage")
def main() -> None:
    """ptz-coverage: distributed PTZ-camera coverage control for drone swarms."""


if __name__ == "__main__":
    main()
