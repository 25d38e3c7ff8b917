"""Emulate the config's CAN drives (CiA 402 over the crane plant) until SIGTERM or Ctrl-C.

Every axis whose drive is ``kind: can`` with an ``emulator:`` section that is not
``in_process`` gets a drive emulator at its node id on its bus (e.g. SocketCAN ``vcan0``), so
``cfstream run`` in another process, or any CANopen master, can drive it; python-can's
``virtual`` bus never leaves its process, so it is refused here (``in_process: true`` is how
to emulate on it). One line per emulator goes to stdout once it is on the bus ("emulating ...",
with the configured interface and channel), then it runs until the process receives SIGTERM
or SIGINT. Faults are injected over the bus, by SDO (0x2001/0x2002,
see :mod:`cfstream.drivers.emulator`), so one emulator process serves a whole test session.
"""

from __future__ import annotations

import argparse
import contextlib
import signal
import threading
from collections.abc import Iterator, Mapping

from cfstream.drivers.can_config import CanSettings, parse_can_settings
from cfstream.drivers.emulator import emulator_for
from cfstream.errors import ConfigError
from cfstream.sim.stepper import CraneStepper
from cfstream.streamer.config import DEFAULT_CONFIG, Config, load_config


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", default=DEFAULT_CONFIG, metavar="FILE",
                        help=f"configuration file (default: {DEFAULT_CONFIG})")


def execute(args: argparse.Namespace) -> int:
    found = emulators_from(load_config(args.config))
    stop = threading.Event()
    with _stop_on_signals(stop), _started(found):
        for name, (settings, _) in found.items():
            print(f"emulating axis {name}: CiA 402 node {settings.node_id} on "
                  f"{settings.bus_name}", flush=True)
        stop.wait()
    return 0


def emulators_from(config: Config) -> dict[str, tuple[CanSettings, CraneStepper]]:
    """(settings, plant) of every axis to emulate out of process, validated."""
    found = {}
    for name, axis in config.axes.items():
        drive = {key: value for key, value in axis.drive.items() if key != "kind"}
        if axis.drive.get("kind") != "can" or "emulator" not in drive:
            continue
        key = f"{axis.key or f'axes.{name}'}.drive"
        with config.naming_the_file():
            settings = parse_can_settings(drive, period=config.period, key=key)
        emulator = settings.emulator
        if emulator is None or emulator.in_process:
            continue  # `emulator: null`, or `cfstream run` starts that one itself
        if settings.interface == "virtual":
            raise ConfigError(f"{key}.interface", "python-can's virtual bus never leaves its "
                                                  "process, so no other process could reach "
                                                  "this emulator: use a bus processes share "
                                                  "(e.g. socketcan on vcan0), or set "
                                                  "emulator.in_process: true for cfstream run "
                                                  "to start it itself")
        found[name] = (settings, emulator.plant.stepper())
    if not found:
        raise ConfigError("axes", "no CAN drive with an emulator section (in_process: false) "
                                  f"in {config.source}")
    return found


@contextlib.contextmanager
def _started(found: Mapping[str, tuple[CanSettings, CraneStepper]]) -> Iterator[None]:
    """Every emulator of ``found`` on its bus; all of them stopped on the way out."""
    with contextlib.ExitStack() as stack:
        for settings, stepper in found.values():
            stack.enter_context(emulator_for(settings, stepper))
        yield


@contextlib.contextmanager
def _stop_on_signals(stop: threading.Event) -> Iterator[None]:
    """SIGTERM and SIGINT end the emulation (after the emulators have left the bus)."""
    previous = {sig: signal.signal(sig, lambda *_: stop.set())
                for sig in (signal.SIGTERM, signal.SIGINT)}
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
