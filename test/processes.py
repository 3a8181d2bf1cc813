"""Processes the tests start: each in a process group of its own, stopped with SIGTERM and
then SIGKILL to the whole group, and every group remembered so that the end of the test run
(test/conftest.py) can fail on any survivor (a launched node orphaned by its launcher, a
worker child of a node that died).
"""

from __future__ import annotations

import os
from pathlib import Path
import signal
import subprocess
import time
from typing import Any

# The process groups started by this test run.
GROUPS: set[int] = set()


def start(argv: list[str], **kwargs: Any) -> subprocess.Popen:
    """``subprocess.Popen(argv, **kwargs)`` as the leader of a new process group."""
    process = subprocess.Popen(argv, start_new_session=True, **kwargs)
    GROUPS.add(process.pid)
    return process


def signal_group(process: subprocess.Popen, signum: int) -> None:
    """Send ``signum`` to the group ``process`` leads, whatever of it still lives."""
    try:
        os.killpg(process.pid, signum)
    except ProcessLookupError:
        pass


def stop(process: subprocess.Popen, timeout: float = 10.0) -> None:
    """End the group ``process`` leads: SIGTERM, then SIGKILL after ``timeout`` s; the
    members that outlive their leader too."""
    signal_group(process, signal.SIGTERM)
    try:
        process.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        pass
    deadline = time.monotonic() + timeout
    while members(process.pid) and time.monotonic() < deadline:
        time.sleep(0.05)
    signal_group(process, signal.SIGKILL)
    if process.poll() is None:
        process.wait()


def members(group: int) -> list[tuple[int, str]]:
    """The live processes (pid, command line) of process group ``group``."""
    found = []
    for entry in Path('/proc').iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / 'stat').read_text()
            # pid (comm) state ppid pgrp ...: the command may hold spaces and parentheses.
            state, _, pgrp = stat[stat.rindex(')') + 2 :].split()[:3]
            if int(pgrp) != group or state == 'Z':
                continue
            command = (entry / 'cmdline').read_bytes().replace(b'\0', b' ').decode()
        except (OSError, ValueError):
            continue
        found.append((int(entry.name), command.strip()))
    return found


def survivors(grace: float = 5.0) -> list[tuple[int, str]]:
    """The members of every group started here still alive after ``grace`` s."""
    deadline = time.monotonic() + grace
    while True:
        alive = [member for group in GROUPS for member in members(group)]
        if not alive or time.monotonic() >= deadline:
            return alive
        time.sleep(0.1)


STOPPING = (1 << (signal.SIGINT - 1)) | (1 << (signal.SIGTERM - 1))


def signal_masks(pid: int) -> tuple[int, int] | None:
    """The blocked and the caught signal masks (SigBlk, SigCgt) of ``pid``; None once gone."""
    try:
        status = Path(f'/proc/{pid}/status').read_text()
    except OSError:
        return None
    fields = dict(line.split(':', 1) for line in status.splitlines() if ':' in line)
    return int(fields['SigBlk'], 16), int(fields['SigCgt'], 16)


def past_its_launch(process: subprocess.Popen, timeout: float = 30.0) -> bool:
    """Wait until ``process`` blocks SIGINT and SIGTERM (the monitor executable's ``env``
    has run its first instructions) or catches SIGTERM (the node's first line has run, had
    the blocked moment passed unseen); False if it ends or the time runs out first."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and process.poll() is None:
        masks = signal_masks(process.pid)
        if masks is None:
            return False
        blocked, caught = masks
        if blocked & STOPPING == STOPPING or caught & (1 << (signal.SIGTERM - 1)):
            return True
        time.sleep(0.0002)
    return False


def lingering(group: int, grace: float = 3.0) -> list[tuple[int, str]]:
    """The members of ``group`` still alive after ``grace`` s (none left: at once)."""
    deadline = time.monotonic() + grace
    while (found := members(group)) and time.monotonic() < deadline:
        time.sleep(0.05)
    return found
