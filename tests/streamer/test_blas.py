"""cfstream runs numpy's OpenBLAS on one thread (streamer/__init__.py), unless told otherwise."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

pytestmark = [
    pytest.mark.skipif(not os.path.isdir("/proc/self/task"),
                       reason="counts threads in /proc/self/task (Linux)"),
    # On one CPU OpenBLAS starts no workers, so one thread would prove nothing.
    pytest.mark.skipif((os.cpu_count() or 1) < 2,
                       reason="OpenBLAS starts one thread per CPU; this machine has one"),
]

#: Threads of a fresh interpreter after importing ``first`` and then numpy.
COUNT = "import {first}, numpy, os; print(len(os.listdir('/proc/self/task')))"


def threads_after(first: str, blas_threads: str | None) -> int:
    env = {k: v for k, v in os.environ.items()
           if k not in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS")}
    if blas_threads is not None:
        env["OPENBLAS_NUM_THREADS"] = blas_threads
    out = subprocess.run([sys.executable, "-c", COUNT.format(first=first)], env=env,
                         capture_output=True, text=True, check=True)
    return int(out.stdout)


def test_importing_streamer_first_leaves_numpy_single_threaded() -> None:
    assert threads_after("streamer", None) == 1


def test_without_streamer_openblas_starts_workers_and_an_explicit_setting_wins() -> None:
    # The baseline the first test is measured against, and OPENBLAS_NUM_THREADS respected.
    assert threads_after("sys", None) > 1
    assert threads_after("streamer", "2") == 2
