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
own two transports, its shared-memory port 8192 deep, as the default participant profile. A
profile the user has chosen in ``FASTRTPS_DEFAULT_PROFILES_FILE`` (set, even empty) is left
alone, as is a choice of Fast DDS's transports (``FASTDDS_BUILTIN_TRANSPORTS``, which the
profile's own transports would override) and any other middleware. Jazzy's Fast DDS 2 reads
that variable's file and then ``DEFAULT_FASTRTPS_PROFILES.xml`` in the working directory
(unless ``SKIP_DEFAULT_XML_FILE`` begins with 1): a default participant profile in the later
file replaces the earlier one, and its other profiles are added. So a file in the working
directory is the user's choice where it has a default participant profile, and otherwise
adds to the node's. Fast DDS 3's profile names (``FASTDDS_DEFAULT_PROFILES_FILE``,
``DEFAULT_FASTDDS_PROFILES.xml``) are not read by Fast DDS 2: set alone, the node takes its
own profile and its log says they are ignored.
"""

from __future__ import annotations

from collections.abc import MutableMapping
import os
from pathlib import Path
from xml.etree import ElementTree

PROFILE = Path(__file__).resolve().with_name('fastdds.xml')
# A profile file that makes none the default: Fast DDS's own defaults, chosen explicitly.
DEFAULTS = PROFILE.with_name('fastdds_defaults.xml')
PORT_QUEUE = 8192  # descriptors in the profile's shared-memory port (fastdds.xml)
# What Fast DDS 2 (ROS 2 Jazzy's) reads: this variable's file, then this file in the working
# directory unless SKIP_DEFAULT_XML_FILE begins with 1 (XMLProfileManager::loadDefaultXMLFile);
# a default participant profile of the later replaces the earlier's. Fast DDS 3 reads the
# FASTDDS_ names instead, which Fast DDS 2 ignores.
PROFILE_VARIABLE = 'FASTRTPS_DEFAULT_PROFILES_FILE'
PROFILE_FILE = 'DEFAULT_FASTRTPS_PROFILES.xml'
SKIP_FILE = 'SKIP_DEFAULT_XML_FILE'
UNREAD = ('FASTDDS_DEFAULT_PROFILES_FILE', 'DEFAULT_FASTDDS_PROFILES.xml')
# Fast DDS 2.13 and later: the builtin transports by name (UDPv4 only, for a container
# without a shared /dev/shm); the profile declares its own, which would override them.
TRANSPORTS_VARIABLE = 'FASTDDS_BUILTIN_TRANSPORTS'
# ROS 2 Jazzy's default middleware is Fast DDS: unset means it too.
FAST_DDS = ('', 'rmw_fastrtps_cpp', 'rmw_fastrtps_dynamic_cpp')


def _fast_dds(environ: MutableMapping[str, str]) -> bool:
    return environ.get('RMW_IMPLEMENTATION', '') in FAST_DDS


def _is_file(name: str | Path) -> bool:
    # os.path.isfile answers False on any OSError: a working directory that cannot be
    # searched hides a file from Fast DDS too, as does a file it may not read.
    return os.path.isfile(name) and os.access(name, os.R_OK)


def _local_name(element: ElementTree.Element) -> str:
    return element.tag.rpartition('}')[2]


# What a PROFILE_FILE in the working directory is to Fast DDS (``_working_file``).
_DEFAULT, _ADDS, _NOT_XML = 'default', 'adds', 'not XML'


def _working_file(environ: MutableMapping[str, str]) -> str | None:
    """What the working directory's default profile file (``PROFILE_FILE``) is to Fast DDS
    there: ``_DEFAULT`` if it has a default participant profile, ``_ADDS`` if not,
    ``_NOT_XML`` if Fast DDS cannot parse it, None if it reads none."""
    if environ.get(SKIP_FILE, '').startswith('1') or not _is_file(PROFILE_FILE):
        return None
    try:
        root = ElementTree.parse(PROFILE_FILE).getroot()
    except (ElementTree.ParseError, OSError, ValueError):
        return _NOT_XML
    # Fast DDS takes the root <profiles>, or the first <profiles> of a root <dds>.
    profiles = root if _local_name(root) == 'profiles' else None
    if profiles is None and _local_name(root) == 'dds':
        profiles = next((c for c in root if _local_name(c) == 'profiles'), None)
    default = profiles is not None and any(
        _local_name(c) == 'participant' and c.get('is_default_profile') == 'true' for c in profiles
    )
    return _DEFAULT if default else _ADDS


def choose_profile(environ: MutableMapping[str, str] = os.environ) -> None:
    """Point Fast DDS at the node's profile, before ROS starts, unless the user chose a
    profile file or Fast DDS's transports, or another middleware runs. A default profile file
    in the working directory is read after it and overrides what it sets itself."""
    if (
        _fast_dds(environ)
        and PROFILE_VARIABLE not in environ
        and TRANSPORTS_VARIABLE not in environ
        and _is_file(PROFILE)  # not where an install without its data files put the module
    ):
        environ[PROFILE_VARIABLE] = str(PROFILE)


def _ignored(environ: MutableMapping[str, str]) -> str:
    """What of Fast DDS 3's names is set, which Fast DDS 2 does not read."""
    variable, file = UNREAD
    names = [variable] if variable in environ else []
    if _is_file(file):
        names.append(f'{file} in the working directory')
    if not names:
        return ''
    return f'; {" and ".join(names)} ignored (Fast DDS 2 reads {PROFILE_VARIABLE})'


def describe(environ: MutableMapping[str, str] = os.environ) -> str:
    """One line for the node's log: which middleware queue stands in front of its inputs."""
    middleware = environ.get('RMW_IMPLEMENTATION', '') or 'rmw_fastrtps_cpp'
    if not _fast_dds(environ):
        return f'middleware {middleware}: its own queues before the subscriptions'
    return f'middleware {middleware}: {_queue(environ)}{_ignored(environ)}'


def _queue(environ: MutableMapping[str, str]) -> str:
    found = _working_file(environ)
    if found == _DEFAULT:
        return f'the Fast DDS profile {PROFILE_FILE} (working directory)'
    queue = _variable_queue(environ)
    if found == _ADDS:
        return f'{queue}, with {PROFILE_FILE} (working directory; no default participant profile)'
    if found == _NOT_XML:
        return f'{queue}; {PROFILE_FILE} in the working directory is not XML: Fast DDS skips it'
    return queue


def _variable_queue(environ: MutableMapping[str, str]) -> str:
    defaults = 'Fast DDS defaults (shared-memory port of 512 messages)'
    if PROFILE_VARIABLE not in environ:
        if TRANSPORTS_VARIABLE in environ:
            chosen = environ[TRANSPORTS_VARIABLE]
            return f"Fast DDS's transports as {TRANSPORTS_VARIABLE}={chosen} chooses them"
        return defaults
    value = environ[PROFILE_VARIABLE]
    if value == str(DEFAULTS):
        return defaults
    if value == str(PROFILE):
        return (
            f'shared-memory port of {PORT_QUEUE} messages '
            f"(beck_monitor's Fast DDS profile {PROFILE})"
        )
    if not value:
        return f'Fast DDS defaults ({PROFILE_VARIABLE} is empty)'
    return f'the Fast DDS profile {value} ({PROFILE_VARIABLE})'
