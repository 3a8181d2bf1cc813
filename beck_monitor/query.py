"""``python -m beck_monitor.query``: the ``query`` command (beck_monitor.tools.query)."""

import sys

from beck_monitor.tools.query import main

if __name__ == '__main__':
    sys.exit(main())
