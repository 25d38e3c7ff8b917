# A crane of your own, not the paper's: an overhead crane with a 6 m hoist cable, a 200 kg hook
# block and a 500 kg load on 1.5 m of rigging. Copy this file and put in your crane's numbers
# (README "Your own crane"). The geometry is written once, under modes: the drive is the
# in-process plant, which simulates that same crane, so every command works before any motor
# is wired (docs/commissioning.md: measuring the modes instead).
#
#   cfstream plan examples/jobs/my-crane-out.yaml --config examples/config-my-crane.yaml

period: 0.035                # s between two velocity setpoints

axes:
  trolley:
    limits:
      v_max: 0.5             # m/s, the trolley drive's top speed
      a_max: 0.4             # m/s^2, its acceleration
      following_error: 0.05  # m: the watchdog trips beyond this (position vs. command)
    modes:
      crane:                 # the two sway modes follow from the geometry: 1.172, 5.219 rad/s
        cable_length: 6.0    # m, trolley pivot to hook (a job's cable_length: another hoist)
        rigging_length: 1.5  # m, hook to the load's centre of mass
        hook_mass: 200.0     # kg, hook block
        payload_mass: 500.0  # kg, the load (a job's payload_mass: 0 is the empty hook)
    hoist:                   # what a job's cable_length and payload_mass may say
      min_length: 2.0        # m
      max_length: 8.0        # m
      max_payload: 1000.0    # kg
    drive:
      kind: plant            # simulated, carrying the crane above; a CiA 402 drive on CAN is
                             # `kind: can` (docs/can.md)
      accel_limit: 0.4       # m/s^2, the drive's own acceleration limit
