"""The engine workers' forkserver (multiprocessing): what it preloads, started once.

Light on purpose (the standard library only): the executable starts the forkserver before it
imports anything heavy, while SIGINT and SIGTERM are blocked (``beck_monitor.ros.main``), so
that the forkserver is born with them blocked until its first preload ignores them and every
engine process is born ignoring them; ``beck_monitor.core.worker`` then uses the running
server.
"""

from __future__ import annotations

import multiprocessing
import multiprocessing.forkserver
import os
import signal

# Modules the forkserver imports once, for every engine process it forks: ``quiet`` first
# (the signals ignored, for a server started by a process that does not ignore them itself).
PRELOAD = ['beck_monitor.core.quiet', 'beck_monitor.core.monitor']


def context() -> multiprocessing.context.BaseContext:
    """The forkserver context with ``PRELOAD`` set."""
    forkserver = multiprocessing.get_context('forkserver')
    forkserver.set_forkserver_preload(PRELOAD)
    return forkserver


def start() -> None:
    """Start the forkserver (and the resource tracker) now; it imports ``PRELOAD`` on its own."""
    context()
    multiprocessing.forkserver.ensure_running()


def stop() -> None:
    """Kill the forkserver, if it runs: the engine processes it forked die with it."""
    pid = getattr(multiprocessing.forkserver._forkserver, '_forkserver_pid', None)
    if pid is not None:
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
