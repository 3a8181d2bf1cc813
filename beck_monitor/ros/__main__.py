"""``python -m beck_monitor.ros``: the monitor node (``beck_monitor.ros.main``)."""

from beck_monitor.ros.main import main

main()
