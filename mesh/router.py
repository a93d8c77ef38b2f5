"""Run a Zenoh router inside a Python process (no zenohd binary needed).

    python -m mesh.router --listen tcp/127.0.0.1:7447 [--config mesh.toml] [--acl acl.json5]
                          [--tls-ca ca.pem --tls-cert router.pem --tls-key router.key] [--lease-ms 2000]
                          [--swarm S --batch-states-hz 10]

``--batch-states-hz`` also forwards swarm S's states in batches (``mesh.batches``: for drones configured
with ``state_batches = true``; ``ptzcov sim`` does this for swarms of more than 16 drones).

Prints one line ``READY zid=<zid> listen=<endpoints>`` on stdout once listening, then runs until
SIGTERM/SIGINT (or stdin closes, with ``--exit-on-stdin-eof``), closing the session on the way out.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from collections.abc import Sequence
from typing import Any

from mesh.config import MeshConfig, TlsConfig, open_session


def router_config(args: argparse.Namespace) -> MeshConfig:
    base = MeshConfig.from_toml(args.config) if args.config else MeshConfig()
    changes: dict[str, Any] = {"mode": "router"}
    if args.listen:
        changes["listen"] = list(args.listen)
    if args.connect:
        changes["connect"] = list(args.connect)
    if args.lease_ms:
        changes["lease_ms"] = args.lease_ms
    if args.acl:
        changes["acl_file"] = args.acl
    if args.swarm:
        changes["swarm"] = args.swarm
    if args.tls_ca:
        changes["tls"] = {"ca": args.tls_ca, "cert": args.tls_cert, "key": args.tls_key,
                          "mtls": not args.no_mtls}
    cfg = base.replace(**changes)
    if not cfg.listen:
        raise SystemExit("mesh.router: give --listen (or listen in the config)")
    assert cfg.tls is None or isinstance(cfg.tls, TlsConfig)
    return cfg


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m mesh.router", description=__doc__.split("\n")[0])
    p.add_argument("--listen", action="append", help="endpoint, e.g. tcp/127.0.0.1:7447 (repeatable)")
    p.add_argument("--connect", action="append", help="another router to join (repeatable)")
    p.add_argument("--config", help="TOML file with a [mesh] table")
    p.add_argument("--swarm")
    p.add_argument("--lease-ms", type=int)
    p.add_argument("--acl", help="JSON5 file holding the access_control object")
    p.add_argument("--tls-ca")
    p.add_argument("--tls-cert")
    p.add_argument("--tls-key")
    p.add_argument("--no-mtls", action="store_true", help="TLS without client certificates")
    p.add_argument("--exit-on-stdin-eof", action="store_true")
    p.add_argument("--batch-states-hz", type=float, help="forward the swarm's states in batches at this rate")
    a = p.parse_args(argv)
    if a.batch_states_hz is not None and not a.swarm:
        raise SystemExit("mesh.router: --batch-states-hz needs --swarm")
    cfg = router_config(a)
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    if a.exit_on_stdin_eof:
        def wait_eof() -> None:
            sys.stdin.read()
            stop.set()

        threading.Thread(target=wait_eof, daemon=True).start()
    with open_session(cfg) as session:
        batcher = None
        if a.batch_states_hz is not None:
            from mesh.batches import StateBatcher

            batcher = StateBatcher(session, cfg.swarm, a.batch_states_hz, cfg.limits, cfg.max_neighbours).start()
        print(f"READY zid={session.info.zid()} listen={','.join(cfg.listen)}", flush=True)
        try:
            while not stop.wait(0.5):
                pass
        finally:
            if batcher is not None:
                batcher.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
