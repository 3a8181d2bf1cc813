"""How the monitor's processes give memory back (the standard library only).

glibc serves a block of at least ``MMAP_THRESHOLD`` bytes by mmap, so that it goes back to the
system when freed. By default glibc raises the threshold to the size of each mmapped block
freed, so after the first identification the large blocks (the window's copies, about 3 MiB
every period, and the identification's own arrays) came from the heaps, which kept them: the
node's RSS rose and fell by up to 16 MiB over a soak, and the engine processes, which run the
identification, kept growing: the node's and theirs summed (PSS) rose from 175 to 208 MiB over a
ten-minute soak (bench/latency.py), 5.7 MiB cycle to cycle, the node's own flat. The node calls
``return_large_blocks`` as it starts; the engine workers' forkserver calls it from its first
preload (``beck_monitor.core.quiet``), and the engine processes it forks inherit the setting.
"""

from __future__ import annotations

MMAP_THRESHOLD = 128 * 1024  # bytes
_M_MMAP_THRESHOLD = -3  # mallopt's option


def return_large_blocks() -> None:
    """Fix glibc's mmap threshold at ``MMAP_THRESHOLD`` (elsewhere a no-op)."""
    try:
        import ctypes

        ctypes.CDLL(None).mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD)
    except (OSError, AttributeError):
        pass
