"""The real-time loop: clocks, the tick schedule, the OS real-time measures, the watchdog, cycle
records and the runner that streams a prepared job to its drives."""
