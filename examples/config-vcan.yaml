# The trolley behind a CiA 402 drive on SocketCAN vcan0, the drive emulator in its own process
# (as a real drive would be). Needs a kernel with vcan (Linux: `modprobe vcan`):
#
#   sudo ip link add dev vcan0 type vcan && sudo ip link set up vcan0
#   cfstream emulate --config examples/config-vcan.yaml &      # the drive, until SIGTERM
#   cfstream run examples/jobs/trolley-4m.yaml --config examples/config-vcan.yaml --log-can bus.log
#
# For a real drive on can0: change channel, node_id, scale and the bitrate (`ip link set can0
# type can bitrate 1000000`), and drop the emulator section.

period: 0.035            # s: one RPDO + SYNC per period

watchdog:
  missed_limit: 5
  missed_window: 50
  feedback_timeout: 3

axes:
  trolley:
    limits:
      v_max: 0.339
      a_max: 0.678
      following_error: 0.05
    modes:
      crane: &paper_crane
        cable_length: 3.8
        rigging_length: 2.3
        hook_mass: 50.0
        payload_mass: 15.0
    drive:
      kind: can
      interface: socketcan
      channel: vcan0
      bitrate: 1000000
      protocol: cia402
      node_id: 5
      mode: csv
      scale:
        counts_per_metre: 100000
      sway_sensor: true
      heartbeat_period: 0.1
      heartbeat_timeout: 0.3
      emulator:
        in_process: false    # `cfstream emulate --config this-file` runs it
        plant:
          crane: *paper_crane
          accel_limit: 0.678
