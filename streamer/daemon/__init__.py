"""The job daemon: supervisor, requests over the control socket, spool, journal, recovery,
the motion thread and systemd's notify protocol; and the client side of the control socket."""
