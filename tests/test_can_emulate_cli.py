"""``cfstream emulate`` as its own process: on the bus until SIGTERM, then gone cleanly."""

from __future__ import annotations

import signal
import subprocess
import sys

import yaml
from can_support import CAN_VIRTUAL_CONFIG, REPO

from streamer.cli import main


def out_of_process_config(tmp_path, **emulator):
    tree = yaml.safe_load(CAN_VIRTUAL_CONFIG.read_text())
    tree["axes"]["trolley"]["drive"]["emulator"].update(emulator)
    path = tmp_path / "config.yaml"
    path.write_text(yaml.safe_dump(tree))
    return path


def test_emulate_runs_until_sigterm(tmp_path):
    config = out_of_process_config(tmp_path, in_process=False)
    process = subprocess.Popen([sys.executable, "-m", "streamer.cli", "emulate", "--config",
                                str(config)], cwd=REPO, stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True)
    try:
        line = process.stdout.readline()
        assert line.startswith("emulating axis trolley: CiA 402 node 5 on ")
        assert process.poll() is None  # still running
        process.send_signal(signal.SIGTERM)
        assert process.wait(timeout=10) == 0
    finally:
        if process.poll() is None:
            process.kill()
    assert process.stderr.read() == ""


def test_emulate_refuses_a_config_without_an_out_of_process_emulator(capsys):
    assert main(["emulate", "--config", str(CAN_VIRTUAL_CONFIG)]) == 2
    assert "in_process: false" in capsys.readouterr().err
