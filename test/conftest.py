"""Keep every test's DDS traffic on this machine and in a domain of its own.

Runs before any test module imports rclpy, and sets ``os.environ`` so that nodes started as
subprocesses inherit the same settings.
"""

import os

# The engine's matrices are tiny; threaded OpenBLAS only adds contention on two cores.
os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
# Domains 1-100 keep Fast DDS's ports valid; the pid spreads concurrent runs (two checkouts, CI
# beside a developer) over different domains. BECK_MONITOR_TEST_DOMAIN_ID pins one explicitly.
os.environ['ROS_DOMAIN_ID'] = os.environ.get('BECK_MONITOR_TEST_DOMAIN_ID') or str(
    1 + os.getpid() % 100
)
