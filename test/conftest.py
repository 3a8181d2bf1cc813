"""Keep every test's DDS traffic on this machine and in a domain of its own.

Runs before any test module imports rclpy, and sets ``os.environ`` so that nodes started as
subprocesses inherit the same settings.
"""

import os
import signal

# The engine's matrices are tiny; threaded OpenBLAS only adds contention on two cores.
os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
# An exported ROS_DOMAIN_ID (or BECK_MONITOR_TEST_DOMAIN_ID, first) is the user's choice and
# kept; otherwise domains 1-100 keep Fast DDS's ports valid, and the pid spreads concurrent
# runs (two checkouts, CI beside a developer) over different domains.
os.environ['ROS_DOMAIN_ID'] = (
    os.environ.get('BECK_MONITOR_TEST_DOMAIN_ID')
    or os.environ.get('ROS_DOMAIN_ID')
    or str(1 + os.getpid() % 100)
)


def pytest_sessionfinish(session, exitstatus):
    """Fail the run on any process a test started that outlived it (and end it)."""
    import processes  # test/processes.py, beside this file

    alive = processes.survivors()
    if not alive:
        return
    for pid, _ in alive:
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    listing = '\n'.join(f'  {pid}: {command}' for pid, command in alive)
    session.config.get_terminal_writer().line(
        f'processes left behind by the tests (killed now):\n{listing}', red=True
    )
    session.exitstatus = 1
