"""Children that die with their parent: a lifeline pipe.

The parent (``ptzcov sim``, or a test) makes a pipe and never writes to it: it keeps the write end open for
as long as it lives and hands the read end to each child it starts (``subprocess.Popen(pass_fds=...)``, the
same fd number in the child). However the parent ends (exit, crash, SIGKILL, out of memory), the kernel
closes its write end and every child's read returns EOF. The child then sends itself SIGTERM and shuts down
as it does on SIGTERM (the companion leaves its vehicle holding and closes its flight record; sitl_mock and
the router close their sockets). If it is still alive ``GRACE_S`` later, the kernel ends it (SIGALRM, whose
default action needs no Python: a child stuck in its shutdown, even in the interpreter's finalisation,
still goes).

Order, as ``Swarm.close()`` keeps it: a child tied with ``last=True`` (the vehicle model, the router) waits,
after the lifeline's EOF, until every other tied child has gone too (up to ``GRACE_S`` + 0.5 s) before it
stops itself. The others hold the write end of a second pipe, the "order" pipe, whose read end the last ones
watch. Without it the companions' hold would go to a vehicle model already gone, and wait out its timeouts.

Not PR_SET_PDEATHSIG: it fires when the *thread* that spawned the child exits, not the process. Not a
``preexec_fn``: unsafe in a threaded parent (Zenoh's threads are always there).

The child side is generic, so that the children need not know about it: ``tie(argv)`` turns a Python
child's argv (``python -m MODULE ...`` or ``python -c CODE ...``) into::

    python -m companion.sim.lifeline --fd R (--hold W | --after R2) -m MODULE ...

which starts the watcher (a daemon thread blocking on ``os.read(R)``) and runs MODULE as ``-m`` would, in
the same process (the pid stays the child's). ``--fd`` is the lifeline's read end, ``--hold`` the order
pipe's write end (kept open, never written), ``--after`` its read end. ``mesh`` and ``sitl_mock`` import
nothing of ours (docs/architecture.md), and with this they need not: their code is unchanged, runs
standalone as before, and holds no copy of the watcher.

Caveat: a ``fork()`` without exec in the parent copies the write ends into the forked child, which then
keeps the lifeline open (the sim never forks: its children are started by exec).
"""

from __future__ import annotations

import builtins
import os
import runpy
import select
import signal
import sys
import threading
import time
from collections.abc import Sequence

MODULE = "companion.sim.lifeline"
#: seconds from the parent's end (for a ``last`` child: from the others' end) to the child being killed if
#: SIGTERM did not end it
GRACE_S = 4
#: the exit status of a child ended by the watcher's own backstop (the parent is gone: nobody reads it)
_BACKSTOP_EXIT = 128 + signal.SIGALRM

_lock = threading.Lock()
_pipes: dict[str, tuple[int, int]] = {}  # "life", "order" -> (read end, write end), kept open until we exit


def _pipe(name: str) -> tuple[int, int]:
    with _lock:
        if name not in _pipes:
            _pipes[name] = os.pipe()  # non-inheritable: only pass_fds hands an end to a child
        return _pipes[name]


def tie(argv: Sequence[str], last: bool = False) -> tuple[list[str], tuple[int, ...]]:
    """``argv`` (a Python interpreter, possibly after a prefix such as ``nice -n 10``, running ``-m MODULE``
    or ``-c CODE``) tied to this process's lifeline, and the fds to pass to ``Popen``. A ``last`` child
    stops only once the others tied to this process have gone too."""
    argv = [str(a) for a in argv]
    interpreter = next((i for i, a in enumerate(argv)
                        if a == sys.executable or os.path.basename(a).startswith("python")), None)
    if interpreter is None:
        raise ValueError(f"not a Python command, cannot tie it to the lifeline: {argv}")
    mode = next((i for i in range(interpreter + 1, len(argv)) if argv[i] in ("-m", "-c")), None)
    if mode is None or mode + 1 >= len(argv):
        raise ValueError(f"only 'python [options] -m MODULE ...' or '-c CODE ...' can be tied: {argv}")
    life = _pipe("life")[0]
    order_r, order_w = _pipe("order")
    order = ("--after", order_r) if last else ("--hold", order_w)
    return [*argv[:mode], "-m", MODULE, "--fd", str(life), order[0], str(order[1]), *argv[mode:]], (life, order[1])


def _wait_eof(fd: int, timeout_s: float | None = None) -> bool:
    """Read ``fd`` until EOF (True) or ``timeout_s`` (False); data, which nobody writes, is ignored."""
    deadline = None if timeout_s is None else time.monotonic() + timeout_s
    while True:
        if deadline is not None:
            ready, _, _ = select.select([fd], [], [], max(0.0, deadline - time.monotonic()))
            if not ready:
                return False
        if not os.read(fd, 512):
            return True


def watch(fd: int, after: int | None = None, grace_s: float = GRACE_S) -> threading.Thread:
    """In the child: a daemon thread that waits for EOF on ``fd`` (the parent gone) and, with ``after``,
    on that (the others gone, for up to ``grace_s`` + 0.5 s), then SIGTERMs this process and, ``grace_s``
    later, ends it."""

    def run() -> None:
        try:
            _wait_eof(fd)
            if after is not None:
                _wait_eof(after, grace_s + 0.5)
        except OSError:  # an fd closed under us: no lifeline to watch
            return
        if signal.getsignal(signal.SIGALRM) in (signal.SIG_DFL, None):
            signal.alarm(max(1, round(grace_s)))  # the kernel ends us then, GIL or no GIL
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(grace_s + 1.0)
        os._exit(_BACKSTOP_EXIT)  # SIGALRM is the child's own, or did not end it

    t = threading.Thread(target=run, name="lifeline", daemon=True)
    t.start()
    return t


def main(argv: Sequence[str] | None = None) -> None:
    """``python -m companion.sim.lifeline --fd R [--hold W | --after R2] (-m MODULE | -c CODE) [ARGS...]``."""
    args = list(sys.argv[1:] if argv is None else argv)
    opts: dict[str, int] = {}
    while len(args) >= 2 and args[0] in ("--fd", "--hold", "--after"):
        opts[args[0][2:]] = int(args[1])
        del args[:2]
    if "fd" not in opts or len(args) < 2 or args[0] not in ("-m", "-c"):
        raise SystemExit(f"usage: python -m {MODULE} --fd R [--hold W | --after R2] (-m MODULE | -c CODE) ...")
    for fd in opts.values():
        os.set_inheritable(fd, False)  # our own children, if any, hold none of them
    watch(opts["fd"], opts.get("after"))
    mode, target, rest = args[0], args[1], args[2:]
    if mode == "-m":
        sys.argv = [target, *rest]  # run_module puts the module's file in argv[0], as -m does
        runpy.run_module(target, run_name="__main__", alter_sys=True)
    else:
        sys.argv = ["-c", *rest]
        exec(compile(target, "<string>", "exec"), {"__name__": "__main__", "__builtins__": builtins})


if __name__ == "__main__":
    main()
