"""Imported first by the engine workers' forkserver: SIGINT and SIGTERM ignored from then on,
the server scheduled as background work (``beck_monitor.core.background``) and its large
blocks given back to the system when freed (``beck_monitor.core.memory``).

Ctrl-C, or a SIGTERM to the node's process group, reaches the forkserver too, which would be
interrupted in its imports (a KeyboardInterrupt traceback) or end under the node; the node
decides when to stop, and ends its children itself. The engine processes forked from the
forkserver inherit the ignored signals and the scheduling. Nothing else should import this
module.
"""

import signal

from beck_monitor.core.background import lower
from beck_monitor.core.memory import return_large_blocks

signal.signal(signal.SIGINT, signal.SIG_IGN)
signal.signal(signal.SIGTERM, signal.SIG_IGN)
lower()
return_large_blocks()
