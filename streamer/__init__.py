"""The real-time side: configuration and jobs, sampler, scheduler, watchdog, daemon and CLI.

Importing it (every ``cfstream`` command does, before numpy is loaded) asks OpenBLAS for one
thread, unless ``OPENBLAS_NUM_THREADS`` is already set: the matrices here are small, and
BLAS worker threads spinning on another core would compete with the streaming thread. With
the other core busy, threaded OpenBLAS made a 10 000-point sensitivity curve 4 to 100 times
slower here (median 0.6-1.0 ms, worst 23 ms) than one thread (0.14-0.17 ms).
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
