"""No move without a request: a short run of the kill-cycle campaign (invariant_support),
once with ENOSPC injected into the daemon's writes (runs anywhere) and once on a small tmpfs
filled for real (needs mount: skipped, saying why, where it is not permitted). The long run
is ``bench/kill_invariant.py --cycles 500``."""

from __future__ import annotations

import contextlib
import random

import pytest
from fault_support import tmpfs
from invariant_support import TMPFS_BYTES, Campaign

#: cycles of each short run: about half a minute each on a loaded machine
CYCLES = 12


@pytest.mark.parametrize("disk", ["injected", "tmpfs"])
def test_no_move_without_a_request_through_kills_full_disks_and_compactions(tmp_path, disk):
    seed = random.randrange(2**32)
    mounted = (tmpfs(tmp_path / "disk", TMPFS_BYTES) if disk == "tmpfs"
               else contextlib.nullcontext(None))
    with mounted as why:
        if why is not None:
            pytest.skip(f"no tmpfs full-disk windows: {why}")
        campaign = Campaign(tmp_path, random.Random(seed),
                            tmp_path / "disk" if disk == "tmpfs" else None)
        outcome = campaign.run(CYCLES)
    report = f"seed {seed}\n{outcome.report()}"
    assert outcome.violations == [], report
    counts = outcome.counts
    assert counts["starts"] >= CYCLES // 2 and counts["moves started"] > 0, report
    assert counts["SIGKILL"] + counts["kill -9 at a random point"] >= CYCLES // 2, report
