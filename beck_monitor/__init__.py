"""beck_monitor: flutter and divergence monitoring of a slender hull under follower thrust.

The stability engine (column, vehicle, params, fem, model, stability, assessment) imports
numpy and scipy only; the ROS 2 node (node) is a thin adapter over it.
"""
