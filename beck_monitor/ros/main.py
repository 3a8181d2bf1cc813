"""The node's first line (``monitor_node``, run by the ``monitor`` executable; also ``python -m
beck_monitor.ros``): SIGINT and SIGTERM are taken from here on.

Importing the node (rclpy, numpy, scipy) takes most of a start; a signal then would end the
process with a KeyboardInterrupt traceback, or by SIGTERM's default action with exit code
-15. So this module, which imports nothing heavy, installs its handlers with both signals
blocked, starts the engine workers' forkserver while they stay blocked (it ignores them from
its first import, and its children are born ignoring them), then unblocks them: until ROS is
initialised, a signal ends the process at once with exit code 0, the forkserver and
multiprocessing's temporary directory gone; from then on ``beck_monitor.ros.node.main`` stops
the node in order, and the process leaves the same way. The interpreter's own start, before
this module runs, is covered by the ``monitor`` executable (``scripts/monitor``), which starts
it with both signals blocked: one sent then is pending here and ends the process the same
way. ``monitor_node`` and ``python -m beck_monitor.ros`` start without it.
"""

from __future__ import annotations

import os
import signal
import sys
from typing import Any


def _before_ros(signum: int, frame: Any) -> None:
    _leave()  # nothing of ROS to clean up yet


def _leave(status: int = 0) -> None:
    """End the process now with exit code ``status``, its forkserver and temporary directory
    gone.

    multiprocessing's own exit handler would wait for an engine process still being started
    (the forkserver's imports can take seconds on a busy machine); nothing of it is needed.
    """
    forkserver = sys.modules.get('beck_monitor.core.forkserver')
    if forkserver is not None:
        forkserver.stop()
    process = sys.modules.get('multiprocessing.process')
    temp = None if process is None else process.current_process()._config.get('tempdir')
    if temp is not None:
        import shutil

        shutil.rmtree(temp, ignore_errors=True)
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(status)


USAGE = """usage: monitor [-h] [--ros-args ...]

The beck_monitor node: the stability margin of a slender hull under follower thrust, from its
thrust, payload and accelerometer topics, with the flutter/divergence state and diagnostics.

  ros2 run beck_monitor monitor --ros-args --params-file monitor.yaml
  ros2 run beck_monitor monitor --ros-args -p payload.mass:=300.0 -r __ns:=/vehicle_1

Its parameters, topics, service and what each output means in every situation: the package's
doc/node.md; its parameter file: share/beck_monitor/config/monitor.yaml."""


def _own_arguments(args: list[str]) -> list[str]:
    """The arguments that are not ROS's: those outside every ``--ros-args`` section (which
    ends at ``--`` or at the end, as rcl reads them).

    rclpy's ``remove_ros_args`` says the same, but this module imports nothing heavy before
    its signal handlers are set (above), and rclpy loads rcl."""
    own, in_ros = [], False
    for a in args[1:]:
        if in_ros:
            in_ros = a != '--'
        elif a == '--ros-args':
            in_ros = True
        else:
            own.append(a)
    return own


def main(args: list[str] | None = None) -> None:
    """Run the monitor until SIGINT or SIGTERM, whenever it comes."""
    own = _own_arguments(sys.argv if args is None else args)
    if any(a in ('-h', '--help') for a in own):
        print(USAGE)
        return
    if own:
        # rcl would ignore them: a --params-file without --ros-args before it would start
        # the monitor on its defaults, not on the file meant.
        print(USAGE.split('\n\n', 1)[0], file=sys.stderr)
        print(
            f'monitor: error: unrecognized arguments: {" ".join(own)} (its parameters, '
            'parameter file and remappings go after --ros-args: monitor --ros-args '
            '--params-file FILE)',
            file=sys.stderr,
        )
        _leave(2)
    # Before the interpreter is re-executed for ROS (the wheels do) and before Fast DDS
    # reads its profile.
    from beck_monitor.ros import dds

    dds.choose_profile()
    stopping = {signal.SIGINT, signal.SIGTERM}
    # Blocked until the handlers below take them: one sent now stays pending, not lost (the
    # monitor executable, scripts/monitor, has blocked both since before the interpreter
    # started, so one sent then is pending already). The handlers come first because
    # multiprocessing's resource tracker unblocks both once it has started it; they are
    # blocked again at once. So the engine workers' forkserver is born with them blocked
    # (its interpreter's start included) until its first preload ignores them
    # (beck_monitor.core.quiet), and the engine processes it forks are born ignoring them;
    # the resource tracker ignores them on its own. Ignoring them here instead would discard
    # one pending.
    signal.pthread_sigmask(signal.SIG_BLOCK, stopping)
    signal.signal(signal.SIGINT, _before_ros)
    signal.signal(signal.SIGTERM, _before_ros)
    try:
        from multiprocessing import resource_tracker

        resource_tracker.ensure_running()
        signal.pthread_sigmask(signal.SIG_BLOCK, stopping)
        from beck_monitor.core import forkserver

        forkserver.start()
    finally:
        signal.pthread_sigmask(signal.SIG_UNBLOCK, stopping)
    from beck_monitor.ros import node

    status = node.main(args)  # the executor, the node and the context go down in order
    _leave(status)
