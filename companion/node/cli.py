"""``ptzcov companion --config FILE``: one drone's companion process (what runs on the onboard computer).

The configuration is read and checked first; a bad file exits with status 2 and a message naming the key,
before any MAVLink or mesh traffic. A vehicle whose failsafe parameters the start-up check refuses
(docs/safety.md) exits with status 3, naming each refused parameter and its value, without taking control.
With a MAVLink signing key and an autopilot that sends unsigned (it cannot sign, or has no key set up), it
exits with status 4, naming the stack and its release.
Any other failure exits with 1. SIGINT/SIGTERM stop it cleanly (status 0): the vehicle is left holding and
the gimbal released.
"""

from __future__ import annotations

import asyncio
import os
import signal
import sys
from pathlib import Path

import click

from companion.coverage.errors import InputError


@click.command("companion")
@click.option("--config", "config_path", required=True, type=click.Path(dir_okay=False, path_type=Path),
              help="The drone's companion configuration (TOML; see docs/config.md).")
@click.option("--check", is_flag=True, help="Only check the configuration and exit.")
def companion_command(config_path: Path, check: bool) -> None:
    """Run this drone's companion: vehicle link, gimbal, camera, mesh and the coverage controller."""
    from companion.node.config import load_config

    try:
        config = load_config(config_path)
    except InputError as exc:
        click.echo(f"ptzcov companion: configuration refused: {exc}", err=True)
        sys.exit(2)
    if check:
        click.echo(f"{config_path}: ok (drone {config.drone_id}, swarm {config.swarm})")
        return
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    # A thread waiting for the GIL asks for it after this long. 1 ms let the setpoint thread in sooner while
    # the tick computed, but on a saturated machine every waiter then wakes each millisecond only to find
    # the holder preempted: 64 companions on two cores ticked 35 % slower than with 20 ms
    # (docs/benchmarks.md, step 8). The tick computes for about a millisecond, so 20 ms costs an idle
    # machine nothing.
    sys.setswitchinterval(0.02)
    from companion.node.app import CompanionApp
    from companion.node.logs import setup_logging

    setup_logging(config.drone_id, config.log_level, config.log_format)
    sys.exit(asyncio.run(_main(CompanionApp(config))))


async def _main(app: object) -> int:
    from companion.node.app import CompanionApp

    assert isinstance(app, CompanionApp)
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    try:
        return await app.run(stop)
    except Exception as exc:  # log it as one structured line, then exit non-zero
        import logging

        logging.getLogger("companion").error("companion failed: %s", exc, exc_info=True)
        return 1
