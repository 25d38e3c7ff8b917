"""B7, B11: a config whose numbers are out of their sane range is one line and exit 2 in every
verb that loads it (run, simulate, daemon start), before any drive is opened."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from cfstream.streamer.cli.main import main

ROOT = Path(__file__).resolve().parents[3]
JOB = str(ROOT / "examples/jobs/trolley-4m.yaml")
PAPER = ROOT / "config.yaml"
CAN = ROOT / "examples/config-can-virtual.yaml"

HOSTILE = [
    # (base config, text replaced, by, the key path named)
    (PAPER, "      crane: *paper_crane\n", "      crane: {payload_mass: 1e300}\n",
     "axes.trolley.drive.crane.payload_mass: must be <= 1e+07, got 1e+300"),
    # the fuzzer's: a plant crane that is no mapping reached the mismatch check (TypeError)
    (PAPER, "      crane: *paper_crane\n", "      crane: heavy\n",
     "axes.trolley.drive.crane: must be a mapping, got text 'heavy'"),
    (PAPER, "payload_mass: 15.0", "payload_mass: 1e-300",
     "axes.trolley.modes.crane.payload_mass: must be 0 or in [0.001, 1e+07] kg, got 1e-300"),
    (PAPER, "cable_length: 3.8", "cable_length: 1e300",
     "axes.trolley.modes.crane.cable_length: must be <= 1000, got 1e+300"),
    (PAPER, "v_max: 0.339", "v_max: 1e7", "axes.trolley.limits.v_max: must be <= 20"),
    (CAN, "v_max: 0.339", "v_max: 1e20", "axes.trolley.limits.v_max: must be <= 20"),
    (CAN, "counts_per_metre: 100000", "counts_per_metre: 1e300",
     "axes.trolley.drive.scale.counts_per_metre: must be <= 1e+09"),
]


# simulate reads a CAN axis's plant, not its drive settings: those cases are run's and daemon's
CASES = [(verb, *case) for verb in ("run", "simulate", "daemon") for case in HOSTILE
         if not (verb == "simulate" and "drive.scale" in case[3])]


@pytest.mark.parametrize(("verb", "base", "old", "new", "words"), CASES)
def test_a_hostile_config_is_one_line_in_every_verb(tmp_path, capsys, verb, base, old, new,
                                                    words):
    text = base.read_text()
    assert old in text
    config = tmp_path / "config.yaml"
    config.write_text(text.replace(old, new))
    argv = {"run": ["run", JOB, "--config", str(config), "--speed", "fast"],
            "simulate": ["simulate", JOB, "--config", str(config)],
            "daemon": ["daemon", "--config", str(config), "--state-dir", str(tmp_path / "s"),
                       "--speed", "fast"]}[verb]
    if verb == "daemon":  # its own process: the daemon sets up logging for the process
        done = subprocess.run([sys.executable, "-m", "cfstream", *argv], capture_output=True,
                              text=True, timeout=120, check=False)
        code, out, err = done.returncode, done.stdout, done.stderr
    else:
        code = main(argv)
        out, err = capsys.readouterr()
    assert (code, out) == (2, "")
    assert err.startswith(f"cfstream {verb}: {words}") and len(err.splitlines()) == 1
