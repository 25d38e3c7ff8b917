# The trolley of config.yaml behind a CiA 402 drive on python-can's virtual bus, all in one
# process: the CAN driver (drivers/can.py) talks CANopen to the drive emulator
# (drivers/emulator.py), which runs the same crane plant as the plant driver behind its
# state machine. Runs anywhere (no CAN hardware, no kernel support):
#
#   cfstream run examples/jobs/trolley-4m.yaml --config examples/config-can-virtual.yaml
#
# For a real bus, see examples/config-vcan.yaml (SocketCAN, emulator as its own process).

period: 0.035            # s: the paper's 35 ms sampling time (one RPDO + SYNC per period)

watchdog:
  missed_limit: 5
  missed_window: 50
  feedback_timeout: 3    # ticks in a row without both TPDOs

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
      interface: virtual     # any python-can interface: socketcan, pcan, kvaser, ...
      channel: cfstream-demo # the virtual bus name (vcan0, can0 for socketcan)
      bitrate: 1000000       # bit/s, for interfaces that set it (SocketCAN: `ip link`)
      protocol: cia402
      node_id: 5
      mode: csv              # cyclic synchronous velocity (0x6060 = 9); pv = profile velocity
      scale:
        counts_per_metre: 100000   # 0x6064 counts per m; velocity 0x60FF/0x606C in counts/s
      sway_sensor: true      # TPDO2 carries the hook deflection (0x2000, um) as well
      heartbeat_period: 0.1  # s, written to 0x1017 at enable
      heartbeat_timeout: 0.3 # s without a heartbeat = drive fault
      emulator:
        in_process: true     # start the emulator in this process, on the same virtual bus
        plant:               # the plant drive's keys (drivers/plant.py)
          crane: *paper_crane
          accel_limit: 0.678
          lag: 0.0
          dead_time: 0.0
