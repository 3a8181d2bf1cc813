"""The middleware's queue in front of the node's subscriptions.

Fast DDS hands a message from one process to another on the same machine through shared
memory: the writer puts a descriptor of it into the reading process's port, a queue of 512
descriptors by default, which the reader's receive thread moves into each subscription's
history. A full port drops whatever comes next, for every topic at once, before the node can
see or count it in its own queues (1000 thrust messages, 500 samples per accelerometer:
``beck_monitor.ros.node``). At the node's design rates (thrust at 5 kHz, three accelerometers
at 500 Hz) 512 descriptors last 79 ms, so a stall of the node's process any longer (the
machine's other work, a hypervisor taking the virtual CPU) lost input although the node's
queues, which hold 0.2 s of thrust, had room (bench/latency.py, part freeze; doc/node.md).

So the node starts Fast DDS with the profile beside this module (``fastdds.xml``): Fast DDS's
own two transports, its shared-memory port 8192 deep. A profile the user has chosen (either
variable below set, even empty, or a default profile file in the working directory) is left
alone, and so is any other middleware.
"""

from __future__ import annotations

from collections.abc import MutableMapping
import os
from pathlib import Path

PROFILE = Path(__file__).resolve().with_name('fastdds.xml')
# A profile file that makes none the default: Fast DDS's own defaults, chosen explicitly.
DEFAULTS = PROFILE.with_name('fastdds_defaults.xml')
PORT_QUEUE = 8192  # descriptors in the profile's shared-memory port (fastdds.xml)
# Fast DDS 2 (ROS 2 Jazzy's) reads the first variable and file, Fast DDS 3 the second.
PROFILE_VARIABLES = ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE')
PROFILE_FILES = ('DEFAULT_FASTRTPS_PROFILES.xml', 'DEFAULT_FASTDDS_PROFILES.xml')
# ROS 2 Jazzy's default middleware is Fast DDS: unset means it too.
FAST_DDS = ('', 'rmw_fastrtps_cpp', 'rmw_fastrtps_dynamic_cpp')


def _fast_dds(environ: MutableMapping[str, str]) -> bool:
    return environ.get('RMW_IMPLEMENTATION', '') in FAST_DDS


def _chosen_file() -> str | None:
    return next((name for name in PROFILE_FILES if Path(name).is_file()), None)


def choose_profile(environ: MutableMapping[str, str] = os.environ) -> None:
    """Point Fast DDS at the node's profile, before ROS starts, unless the user chose one or
    another middleware runs."""
    if (
        _fast_dds(environ)
        and not any(name in environ for name in PROFILE_VARIABLES)
        and _chosen_file() is None
        and PROFILE.is_file()  # not where an install without its data files put the module
    ):
        environ[PROFILE_VARIABLES[0]] = str(PROFILE)


def describe(environ: MutableMapping[str, str] = os.environ) -> str:
    """One line for the node's log: which middleware queue stands in front of its inputs."""
    middleware = environ.get('RMW_IMPLEMENTATION', '') or 'rmw_fastrtps_cpp'
    if not _fast_dds(environ):
        return f'middleware {middleware}: its own queues before the subscriptions'
    chosen = [(name, environ[name]) for name in PROFILE_VARIABLES if name in environ]
    if chosen and all(value == str(DEFAULTS) for _, value in chosen):
        return f'middleware {middleware}: Fast DDS defaults (shared-memory port of 512 messages)'
    if chosen and all(value == str(PROFILE) for _, value in chosen):
        return (
            f'middleware {middleware}: shared-memory port of {PORT_QUEUE} messages '
            f"(beck_monitor's Fast DDS profile {PROFILE})"
        )
    if not chosen:
        found = _chosen_file()
        if found is not None:
            return f'middleware {middleware}: the Fast DDS profile {found} (working directory)'
        return f'middleware {middleware}: Fast DDS defaults (shared-memory port of 512 messages)'
    name, value = chosen[0]
    if not value:
        return f'middleware {middleware}: Fast DDS defaults ({name} is empty)'
    return f'middleware {middleware}: the Fast DDS profile {value} ({name})'
