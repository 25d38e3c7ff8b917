"""What the vcan suite's conftest and tests share: the interface, its check, the config."""

from __future__ import annotations

import errno
import socket
import sys
from pathlib import Path

import yaml

TESTS = Path(__file__).resolve().parents[1]
if str(TESTS) not in sys.path:
    sys.path.insert(0, str(TESTS))  # can_support, shared with the virtual-bus suite

REPO = TESTS.parent
CHANNEL = "vcan0"


def vcan_unavailable() -> str | None:
    """Why SocketCAN on vcan0 cannot be used here, or None when it can."""
    try:
        sock = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
    except OSError as exc:
        if exc.errno == errno.EAFNOSUPPORT:
            return (f"no AF_CAN in this kernel (errno {exc.errno}: {exc.strerror}); "
                    f"tests/vcan/run runs this suite in a VM with a stock kernel")
        return f"cannot open a CAN socket: {exc}"
    with sock:
        try:
            sock.bind((CHANNEL,))
        except OSError as exc:
            return (f"no {CHANNEL} ({exc.strerror}): ip link add dev {CHANNEL} type vcan && "
                    f"ip link set up {CHANNEL}")
    return None


def vcan_config_tree() -> dict:
    """examples/config-vcan.yaml with timeouts that tolerate a software-emulated VM on a
    loaded machine, where the emulator's process may go unscheduled for a good fraction of a
    second: the heartbeat's timeout (on virtual time also the longest a read waits for a
    tick's TPDOs), and the SDO and state-machine deadlines of enable and disable."""
    tree = yaml.safe_load((REPO / "examples" / "config-vcan.yaml").read_text())
    tree["axes"]["trolley"]["drive"].update(
        heartbeat_period=0.05, heartbeat_timeout=2.0, feedback_wait=0.03, sdo_timeout=5.0,
        state_timeout=10.0)
    return tree
