"""The real-time side: configuration and jobs, sampler, scheduler, watchdog, daemon and CLI.

Importing it (every ``cfstream`` command does, before numpy is loaded) asks OpenBLAS for one
thread, unless ``OPENBLAS_NUM_THREADS`` is already set: the matrices here are small, and
BLAS worker threads spinning on another core would compete with the streaming thread (the
figures are in docs/timing.md). The benchmarks import it first for the same reason.
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
