# Two axes on the in-process plant: the trolley of config.yaml and the bridge moving the same
# double pendulum at right angles (small swings: the two directions decouple, one plant each).
# Run: cfstream run examples/jobs/two-axis.yaml --config examples/config-two-axis.yaml

period: 0.035

axes:
  trolley:
    limits: {v_max: 0.339, a_max: 0.678, following_error: 0.05}
    modes:
      crane: &paper_crane {cable_length: 3.8, rigging_length: 2.3, hook_mass: 50.0,
                           payload_mass: 15.0}
    drive: {kind: plant, crane: *paper_crane, accel_limit: 0.678}
  bridge:
    limits: {v_max: 0.25, a_max: 0.5, following_error: 0.05}
    modes:
      crane: *paper_crane
    drive: {kind: plant, crane: *paper_crane, accel_limit: 0.5}
