# A crane of your own: a small workshop gantry, not the paper's. Copy this file and put in
# your crane's numbers (README "Your own crane in ten minutes"). The drive is the in-process
# plant (the same geometry, simulated), so every command works before any motor is wired.
#
#   cfstream plan examples/jobs/my-crane-out.yaml --config examples/config-my-crane.yaml

period: 0.035                # s between two velocity setpoints

axes:
  trolley:
    limits:
      v_max: 0.4             # m/s, the trolley drive's top speed
      a_max: 0.8             # m/s^2, its acceleration
      following_error: 0.05  # m: the watchdog trips beyond this (position vs. command)
    modes:
      crane: &my_crane       # the two sway modes follow from the geometry: 1.667, 7.597 rad/s
        cable_length: 2.5    # m, trolley pivot to hook
        rigging_length: 1.2  # m, hook to the load's centre of mass
        hook_mass: 20.0      # kg, hook block
        payload_mass: 80.0   # kg, the load
    drive:
      kind: plant            # simulated; a CiA 402 drive on CAN is `kind: can` (docs/can.md)
      crane: *my_crane
      accel_limit: 0.8       # m/s^2, the drive's own acceleration limit
