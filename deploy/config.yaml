# cfstream's configuration as deploy/cfstream.service runs it (docs/daemon.md installs it as
# /etc/cfstream/config.yaml): the repository's config.yaml with the real-time measures on that
# keep the loop on time beside the gateways (docs/timing.md). Replace the axes by your crane's.
# tests/test_packaging.py checks that it differs from config.yaml in `realtime:` only.

period: 0.035            # s: the paper's 35 ms sampling time

realtime:                # what a plant runs (bench/opcua_load.py, bench/hmi_load.py measure it)
  sched_fifo: true       # SCHED_FIFO while streaming: the unit's LimitRTPRIO=50 grants it
  priority: 50           # the loop's; the daemon's supervisor runs at 49 while a move streams
  cpu_affinity: []       # e.g. [1] to pin the streaming thread to CPU 1
  mlockall: false        # lock memory: no page faults in the loop (needs a memlock limit)
  hold_gc: false         # freeze and disable Python's garbage collector during a move
  cpu_dma_latency: null  # us, e.g. 0: while streaming, CPUs poll when idle instead of halting
                         # (PM QoS; faster, cheaper wake-ups, but no idle core rests; needs
                         # write access to /dev/cpu_dma_latency)

watchdog:
  missed_limit: 5        # trip when more than 5 deadlines are missed ...
  missed_window: 50      # ... within the last 50 ticks
  feedback_timeout: 3    # trip after 3 ticks in a row without drive feedback

axes:
  trolley:
    limits:
      v_max: 0.339           # m/s, the paper's velocity limit
      a_max: 0.678           # m/s^2, the paper's acceleration
      following_error: 0.05  # m, |position - commanded position| that trips the watchdog
    modes:
      crane: &paper_crane    # derived: 1.4515 and 2.6065 rad/s (the paper: 1.45, 2.61)
        cable_length: 3.8    # m, trolley to hook
        rigging_length: 2.3  # m, hook to payload
        hook_mass: 50.0      # kg
        payload_mass: 15.0   # kg
    drive:
      kind: plant            # the crane simulated in-process, advanced Ts per setpoint
      crane: *paper_crane
      accel_limit: 0.678     # m/s^2, the drive's own limit (sim.drive_model.DriveModel): the
                             # crane's maximum acceleration, no more. A skipped tick (overrun)
                             # is caught up at this rate; what it costs shows in the summary.
      lag: 0.0               # s, velocity-loop time constant
      dead_time: 0.0         # s
