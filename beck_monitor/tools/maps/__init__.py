"""The stability maps: sweeps (the data), csvfiles and plots; the command line is
``beck_monitor.tools.stability_map``."""
