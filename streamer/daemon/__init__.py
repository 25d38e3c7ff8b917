"""The job daemon: its supervisor (main loop, signals, systemd), its state and the journal that
keeps it, start-up recovery, the intake of jobs from the spool, the control socket's requests,
the machine (config and drives), the motion thread and its hand-off; and the client side of
the control socket."""
