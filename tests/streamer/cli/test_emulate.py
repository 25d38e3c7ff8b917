"""``cfstream emulate`` as its own process: on the bus until SIGTERM, then gone cleanly; a bus
no other process can reach is refused."""

from __future__ import annotations

import os
import signal
import subprocess
import sys

import yaml
from can_support import CAN_VIRTUAL_CONFIG, MULTICAST_LIKE_BACKEND, REPO

from cfstream.streamer.cli.main import main

#: ``cfstream emulate`` with ``interface: udp_multicast`` served by can_support's
#: MulticastLikeBus (the virtual bus underneath: this host may have no multicast, no msgpack)
EMULATE_ON_MULTICAST_LIKE = f"""
import sys
import can
can.interfaces.BACKENDS["udp_multicast"] = {MULTICAST_LIKE_BACKEND!r}
from cfstream.streamer.cli.main import main
sys.exit(main(["emulate", *sys.argv[1:]]))
"""
MULTICAST_GROUP = "239.74.163.2"


def out_of_process_config(tmp_path, drive=None, **emulator):
    tree = yaml.safe_load(CAN_VIRTUAL_CONFIG.read_text())
    tree["axes"]["trolley"]["drive"].update(drive or {})
    tree["axes"]["trolley"]["drive"]["emulator"].update(emulator)
    path = tmp_path / "config.yaml"
    path.write_text(yaml.safe_dump(tree))
    return path


def test_emulate_runs_until_sigterm_and_names_its_bus_as_configured(tmp_path):
    config = out_of_process_config(tmp_path, {"interface": "udp_multicast",
                                              "channel": MULTICAST_GROUP}, in_process=False)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(REPO / "tests"), str(REPO)]))
    process = subprocess.Popen([sys.executable, "-c", EMULATE_ON_MULTICAST_LIKE, "--config",
                                str(config)], cwd=REPO, env=env, stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True)
    try:
        line = process.stdout.readline()
        # as configured (python-can's udp_multicast gives its channel_info as "unknown")
        assert line == (f"emulating axis trolley: CiA 402 node 5 on "
                        f"udp_multicast:{MULTICAST_GROUP}\n")
        assert process.poll() is None  # still running
        process.send_signal(signal.SIGTERM)
        assert process.wait(timeout=10) == 0
    finally:
        if process.poll() is None:
            process.kill()
    assert process.stderr.read() == ""


def test_emulate_refuses_the_virtual_bus_out_of_process_by_key_path(tmp_path):
    # nobody could drive this emulator: it used to run, unreachable, until killed
    config = out_of_process_config(tmp_path, in_process=False)
    done = subprocess.run([sys.executable, "-m", "cfstream", "emulate", "--config",
                           str(config)], cwd=REPO, capture_output=True, text=True, timeout=30)
    assert done.returncode == 2 and done.stdout == ""
    [line] = done.stderr.splitlines()
    assert line.startswith("cfstream emulate: axes.trolley.drive.interface: python-can's "
                           "virtual bus never leaves its process")
    assert "in_process: true" in line


def test_emulate_refuses_a_config_without_an_out_of_process_emulator(capsys):
    assert main(["emulate", "--config", str(CAN_VIRTUAL_CONFIG)]) == 2
    assert "in_process: false" in capsys.readouterr().err


def test_emulate_reads_an_empty_emulator_section_as_none(tmp_path, capsys):
    # "emulator:" with no value parses as None: the same as no emulator section
    tree = yaml.safe_load(CAN_VIRTUAL_CONFIG.read_text())
    tree["axes"]["trolley"]["drive"]["emulator"] = None
    config = tmp_path / "config.yaml"
    config.write_text(yaml.safe_dump(tree))
    assert main(["emulate", "--config", str(config)]) == 2
    assert "no CAN drive with an emulator section (in_process: false)" in capsys.readouterr().err
