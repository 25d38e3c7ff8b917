"""The real-time loop: clocks, the tick schedule, the watchdog, cycle records and the runner
that streams a prepared job to its drives."""
