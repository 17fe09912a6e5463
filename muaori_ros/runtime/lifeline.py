"""Node processes that end with the process that started them, whatever ends it.

A graph's starter (a test, `RosGraph`, a launch file) may die without running any `finally`:
a timeout that kills pytest, SIGKILL, a crash. Its node processes would then go on under PID 1
(one at 5-7 % of a core each). So the starter puts its own PID in the child's environment
(`child_environment`), and the child, first thing, binds itself to that parent
(`bind_to_parent`): on Linux the kernel sends it SIGTERM the moment the parent dies
(prctl PR_SET_PDEATHSIG, which survives exec); elsewhere a daemon thread looks at the parent
once a second. SIGTERM is the stop a node handles like Ctrl-C (the sequencer still commands
its pump stop). A node started by hand, with no such variable, is left alone: a user's
`nohup ros2 run ...` must outlive the shell.

The kernel's signal is tied to the thread that started the child: start node processes from
a thread that lives as long as the graph (the main thread, as everything here does).
"""
from __future__ import annotations

import ctypes
import os
import signal
import sys
import threading
import time

PARENT_ENV = "MUAORI_PARENT_PID"
PR_SET_PDEATHSIG = 1          # linux/prctl.h
POLL_S = 1.0


def child_environment(env: dict[str, str] | None = None) -> dict[str, str]:
    """A copy of `env` (default: this process's) that binds a child to this process."""
    child = dict(os.environ if env is None else env)
    child[PARENT_ENV] = str(os.getpid())
    return child


def bind_to_parent(signum: int = signal.SIGTERM) -> bool:
    """If the environment names a parent, get `signum` when it dies; True if bound.

    A parent already gone (it died between starting us and now) sends the signal at once."""
    text = os.environ.get(PARENT_ENV, "")
    if not text.isdigit():
        return False
    parent = int(text)
    if sys.platform.startswith("linux"):
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.prctl(PR_SET_PDEATHSIG, int(signum), 0, 0, 0) != 0:
            _watch(parent, signum)      # no prctl (a sandbox): watch instead
    else:
        _watch(parent, signum)
    if os.getppid() != parent:
        os.kill(os.getpid(), signum)
    return True


def _watch(parent: int, signum: int) -> None:
    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(POLL_S)
        os.kill(os.getpid(), signum)
    threading.Thread(target=watch, daemon=True, name="muaori-lifeline").start()
