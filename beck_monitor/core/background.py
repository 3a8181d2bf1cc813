"""How the engine processes are scheduled: as background work (the standard library only).

The forkserver of the engine workers calls ``lower`` from its first preload
(``beck_monitor.core.quiet``), before its heavy imports, so that it and every engine process
it forks inherit it: on a busy machine the node's own thread, which answers thrust, comes
first.
"""

from __future__ import annotations

import os

NICENESS = 10  # added to the nice value of the process that calls ``lower``


def lower() -> None:
    """Schedule the calling process as background work.

    SCHED_BATCH (Linux: CPU-bound work that does not preempt others as it wakes) at
    ``NICENESS`` more. The policy is set whatever the process inherited: a node started at a
    real-time priority (``chrt -f``, a launch prefix) would otherwise pass it on to window
    searches that hold a core for seconds, above every ordinary process of the vehicle.
    Leaving a real-time policy needs no privilege; a policy the process may not leave
    (SCHED_IDLE, already lower) stays.
    """
    batch = getattr(os, 'SCHED_BATCH', None)
    if batch is not None:
        try:
            os.sched_setscheduler(0, batch, os.sched_param(0))
        except OSError:
            pass
    os.nice(NICENESS)
