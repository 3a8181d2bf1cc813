"""beck_monitor: flutter and divergence monitoring of a slender hull under follower thrust.

The stability engine (settings, column, vehicle, fem, model, stability, assessment,
sensitivity, robust) imports numpy and scipy only; so does the monitor's core (monitor,
diagnostics, worker). The ROS 2 node (node) is a thin adapter over the core.
"""
