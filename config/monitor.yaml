# Parameters of the beck_monitor node; the table of record is beck_monitor/core/params.py
# (test/test_config.py keeps the two equal). Use with:
#   monitor --ros-args --params-file config/monitor.yaml
# Keyed /** so it applies under any namespace and node name (-r __ns:=/v1, -r __node:=...):
# a section keyed by the bare node name would be silently ignored there.
# Doubles are written with a decimal point so ROS declares them as doubles.
/**:
  ros__parameters:
    vehicle:
      length: 6.0                       # m, hull length L
      bending_stiffness: 1100000.0      # N m^2, bending stiffness EI
      mass_per_length: 40.0             # kg/m, distributed mass m
      foundation_stiffness: 2000.0      # N/m^2, Winkler stiffness k of the flow
      internal_damping_time: 0.0        # s, Kelvin-Voigt retardation time E*/E
      external_damping: 0.0             # N s/m^2, viscous damping c of the flow
    payload:
      mass: 60.0                        # kg
      position: 3.0                     # m from the clamped end (drag point)
      rotary_inertia: 0.0               # kg m^2, about the transverse axis
    support:
      stiffness: 200000.0               # N/m, 0.0 for no support
      rigid: false                      # bool, true ignores support.stiffness
      follows_payload: true             # bool, support placed at the payload
      position: 3.0                     # m from the clamped end, when not following the payload
    model:
      elements: 40                      # count, finite elements along the hull
      modes: 16                         # count, modes of the reduced model (0: full model)
      p_max: 150.0                      # dimensionless, largest P L^2 / EI searched
    monitor:
      warn_margin: 0.2                  # dimensionless, 1 - thrust / critical thrust
      stale_timeout: 1.0                # s, thrust older than this is stale (0: never)
      diagnostics_period: 1.0           # s, /diagnostics period; hold before deferred work
      hardware_id: 'hull'               # string, hardware_id in /diagnostics
    vibration:                          # accelerometers (sensor_msgs/Imu); empty: none
      topics: []                        # e.g. [accelerometer_0, accelerometer_1, accelerometer_2]
      positions: []                     # m from the clamped end, e.g. [1.5, 4.0, 6.0]
    identification:                     # damping learnt from the vibration (doc/identification.md)
      use: true                         # bool, identified damping intervals replace uncertainty.*'s
      window: 300.0                     # s of sample stamps identified at once
      period: 60.0                      # s of sample stamps between identifications
      stale_after: 600.0                # s, older identifications are not used
      modes: 3                          # count, lowest modes identified
      frequency_tolerance: 0.02         # dimensionless, beyond it (and 3 sigma): model mismatch
      thrust_band: 0.01                 # dimensionless, of the critical thrust: one segment
    uncertainty:                        # intervals of the worst case (min = max: not uncertain)
      internal_damping_time_min: 0.0    # s, Kelvin-Voigt retardation time
      internal_damping_time_max: 0.001  # s: any small real hull damping (the paradox)
      external_damping_min: 0.0         # N s/m^2, viscous damping of the flow
      external_damping_max: 0.0         # N s/m^2
      foundation_stiffness_min: 0.0     # N/m^2, Winkler stiffness of the flow
      foundation_stiffness_max: 0.0     # N/m^2
      support_stiffness_min: 0.0        # N/m, intermediate support stiffness
      support_stiffness_max: 0.0        # N/m
      payload_mass_min: 0.0             # kg
      payload_mass_max: 0.0             # kg
