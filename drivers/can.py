"""The ``can`` drive: a CiA 402 velocity drive on a CAN bus, through python-can and canopen.

Enable (each step bounded by a timeout, each failure a DriveError that names it; nothing moves
before the last step): NMT PRE-OPERATIONAL, SDO producer heartbeat time (0x1017; the first
SDO, so a missing drive is reported here), wait for a heartbeat, SDO modes of operation (0x6060),
communication cycle period (0x1006), target velocity 0 and the PDO mappings, NMT OPERATIONAL,
then controlword / statusword by SDO through shutdown, switch on, enable operation (a drive in
FAULT is reset first only when ``fault_reset`` is set).

Every tick, :meth:`CanDrive.write` sends exactly one RPDO (controlword + target velocity) and
then one SYNC; the drive answers with two TPDOs (statusword + velocity actual, position actual
[+ hook deflection]) which :meth:`CanDrive.read` waits for, at most ``feedback_wait`` (on
virtual time, ``--speed fast``, longer: see :meth:`CanDrive._read`). A fault
(:attr:`CanDrive.fault`, latched until the next enable) is: no heartbeat for
``heartbeat_timeout``, a heartbeat reporting the node out of NMT OPERATIONAL, no TPDO for
``feedback_timeout``, an EMCY (its code is logged), the statusword's fault bit or the drive
leaving OPERATION ENABLED, or ``tx_drop_limit`` ticks in a row whose frames could not be queued
(ENOBUFS: each send is retried for ``tx_retry_time`` first; dropped ticks are counted).

The traffic log (:meth:`CanDrive.record_traffic`, ``--log-can``) records our own frames as the
bus hands them back, so it needs an interface that can (python-can's ``receive_own_messages``);
one that cannot (udp_multicast) is refused when the log is asked for, before any enable. The
file is created (or truncated) only at the first enable: a job refused before that (its plan,
another drive's settings) leaves an earlier log as it was. cfstream opens it (checked, never
blocking: a FIFO put there after the check is refused at that enable, before the drive is asked
anything) and hands it to python-can's writer for the suffix.

Settings: see :mod:`drivers.can_config`. Frames and timing are checked by tests/test_can_*.py
over python-can's virtual bus and by tests/vcan/ over SocketCAN.
"""

from __future__ import annotations

import copy
import gzip
import io
import logging
import os
import pathlib
import queue
import struct
import tempfile
import threading
import time
from collections.abc import Mapping
from typing import Any, BinaryIO

import can
import canopen
from can.io.generic import BinaryIOMessageWriter, FileIOMessageWriter, TextIOMessageWriter
from canopen.emcy import EmcyError
from canopen.pdo import PdoMap
from canopen.sdo import SdoAbortedError, SdoCommunicationError

from cfstream.drivers.base import Drive, DriveState, Feedback
from cfstream.drivers.can_config import CanSettings, OwnFramesRefused, parse_can_settings
from cfstream.drivers.cia402 import (
    COMMUNICATION_CYCLE_PERIOD,
    CONTROLWORD,
    DEFLECTION_UNITS_PER_METRE,
    DISABLE_OPERATION,
    FAULT_BIT,
    HOOK_DEFLECTION,
    MODES_OF_OPERATION,
    POSITION_ACTUAL,
    PRODUCER_HEARTBEAT_TIME,
    RPDO_BASE,
    RPDO_COMMAND,
    STATUSWORD,
    SYNC_COB_ID,
    TARGET_VELOCITY,
    TPDO_BASE,
    VELOCITY_ACTUAL,
    Command,
    PdoLayout,
    State,
    UnknownStatus,
    decode_state,
    saturate_i32,
    step_towards_enabled,
    tpdo_layouts,
)
from cfstream.drivers.emulator import DriveEmulator, emulator_for
from cfstream.drivers.sdo import read_integer, write_integer
from cfstream.errors import ConfigError, DriveError
from cfstream.outfile import open_in_place
from cfstream.sim.crane import hung
from cfstream.sim.stepper import CraneStepper

logger = logging.getLogger(__name__)

#: receive poll interval of the bus reader thread (s): bounds how long close() waits for it
_NOTIFIER_CYCLE = 0.05
#: pause between statusword polls while waiting for a state change (s)
_POLL_INTERVAL = 0.002
#: pause between send retries while the transmit queue is full (s)
_RETRY_INTERVAL = 0.0002
#: At close, how long the traffic log waits for the bus reader to hand it the frames we sent
#: last (our own frames come back through the reader, a moment after they were sent).
_LOG_FLUSH_TIMEOUT = 0.5
_LOG_FLUSH_POLL = 0.002
#: most state-machine steps an enable may take (FAULT -> ... -> OPERATION ENABLED is 4)
_MAX_STEPS = 8
#: python-can's Logger writes a name ending so through gzip, in the format of the suffix before
_GZIP_SUFFIX = ".gz"
#: the writers that take an open file, in text or in binary: a writer that opens the file
#: itself (SqliteWriter, .db) could block on a FIFO put there after the check
_FILE_WRITERS = (TextIOMessageWriter, BinaryIOMessageWriter)


class _Recorder(can.Listener):
    """A python-can logger fed through a queue by its own thread, so that writing the file
    (BLF compresses) never delays the TPDOs behind it on the bus reader thread.

    Frames are heard from the moment the bus opens, but the file is opened (created or
    truncated) only by :meth:`start`: until then they wait in the queue, and a recorder
    stopped without being started writes nothing. The file is opened here, as every file
    cfstream writes for the user is (:func:`cfstream.outfile.open_in_place`: non-blocking,
    refused unless a regular file or a character device), and handed to python-can's writer
    ``writer`` open: python-can's own open would block on a FIFO put at the path after the
    check, with the drive thread in :meth:`start` at enable.

    BLF stores the channel as a 16-bit number that python-can takes from the channel name's
    trailing digits ("bus-1234567" does not fit); a recording holds one bus, so BLF frames are
    written without a channel (the writer's default, 1). A frame the writer still refuses is
    counted and reported when the log closes, instead of silently ending the recording.
    """

    def __init__(self, path: str, writer: type[FileIOMessageWriter[Any]]) -> None:
        self.path = path
        self._writer = writer
        self._file: BinaryIO | None = None  # the file under the writer, once started
        self._logger: FileIOMessageWriter[Any] | None = None  # the writer, once started
        self._without_channel = False
        self._unwritten = 0
        self._own_heard = 0  # our own frames handed over by the bus reader (its one writer)
        self._queue: queue.SimpleQueue[can.Message | None] = queue.SimpleQueue()
        self._thread = threading.Thread(target=self._write, name="cfstream-can-log",
                                        daemon=True)

    @property
    def started(self) -> bool:
        return self._logger is not None

    def start(self, *, new: bool = False) -> None:
        """Open the file for python-can's writer and write what was heard so far, then every
        frame as it comes (once: later calls find it open); with ``new``, only a file made
        here (FileExistsError otherwise). ConfigError naming ``--log-can`` if the path is no
        longer a file that may be written (a FIFO, a socket, a directory), OSError if it
        cannot be opened."""
        if self._logger is not None:
            return
        file = open_in_place(self.path, "--log-can", new=new)
        try:
            self._logger = self._writer(file=self._format(file))
        except BaseException:
            file.close()
            raise
        self._file = file
        self._without_channel = isinstance(self._logger, can.BLFWriter)
        self._thread.start()

    def _format(self, file: BinaryIO) -> BinaryIO | gzip.GzipFile | io.TextIOWrapper:
        """``file`` as the writer takes it, as python-can's Logger would have opened it: text
        (UTF-8, whatever the locale: the frames are ASCII) or binary, through gzip for a name
        ending in .gz."""
        binary: BinaryIO | gzip.GzipFile = file
        if pathlib.PurePath(self.path).suffix.lower() == _GZIP_SUFFIX:
            binary = gzip.GzipFile(fileobj=file, mode="wb")  # (never closes ``file``: stop)
        if issubclass(self._writer, TextIOMessageWriter):
            return io.TextIOWrapper(binary, encoding="utf-8")
        return binary

    def start_if_new(self) -> None:
        """:meth:`start` if the file does not exist yet (created here exclusively, so that
        one made meanwhile is not truncated either); an existing file is left as it was. Only
        at close: a file that cannot be made is logged, not raised."""
        try:
            self.start(new=True)
        except FileExistsError:
            return
        except OSError as exc:
            logger.warning("%s: traffic log not written: %s", self.path, exc.strerror)

    def on_message_received(self, msg: can.Message) -> None:
        self._queue.put(msg)
        if not msg.is_rx:
            self._own_heard += 1

    def wait_for_own(self, count: int, timeout: float) -> int:
        """Wait until ``count`` of our own frames have been heard; return how many are
        still missing (0 once they all are). Polled: only close waits, and the bus reader
        that counts should not take a lock per frame for it."""
        deadline = time.monotonic() + timeout
        while self._own_heard < count and time.monotonic() < deadline:
            time.sleep(_LOG_FLUSH_POLL)
        return max(0, count - self._own_heard)

    def _write(self) -> None:
        writer = self._logger
        if writer is None:  # (the thread is started once the writer is open)
            return
        while (msg := self._queue.get()) is not None:
            if self._without_channel:
                msg = copy.copy(msg)
                msg.channel = None
            try:
                writer.on_message_received(msg)
            except (ValueError, struct.error):
                self._unwritten += 1

    def stop(self) -> None:
        """Write what is queued, then close the file (idempotent: canopen and the notifier
        may both stop their listeners; never started, it has no file and writes nothing)."""
        if not self._thread.is_alive() or self._logger is None:  # (alive: it has the writer)
            return
        self._queue.put(None)
        self._thread.join()
        self._logger.stop()
        if self._file is not None:  # (closed with the writer's, unless under gzip)
            self._file.close()
        if self._unwritten:
            logger.warning("%s: %d frames could not be written to the log", self.path,
                           self._unwritten)


def _check_log_path(path: str) -> type[FileIOMessageWriter[Any]]:
    """python-can's writer for the traffic log's suffix, or ConfigError naming ``--log-can``
    if it has none, or one that opens the file itself; without creating or truncating
    ``path``: python-can's own dispatch by suffix (``can.Logger``: its table
    ``can.io.MESSAGE_WRITERS``, the plugins, gzip) is asked, on a file of the same name in a
    directory of its own, and the class of the writer it makes is the one for ``path``.
    Whether ``path`` itself can be written is the caller's to check (streamer.loop.axes, for
    every axis before any is enabled); here, a file that cannot be made fails the first
    enable, before anything is sent to the drive."""
    with tempfile.TemporaryDirectory(prefix="cfstream-log-can-") as directory:
        try:
            probe = can.Logger(os.path.join(directory, os.path.basename(path)))
            probe.stop()
        except (ValueError, NotImplementedError) as exc:  # unknown suffix; .mf4 sans asammdf
            raise ConfigError("--log-can", f"{exc} (use .asc, .blf or .log)") from None
        except OSError as exc:  # a name the file system refuses (too long)
            raise ConfigError("--log-can", f"cannot write {path}: {exc.strerror}") from None
    if not isinstance(probe, _FILE_WRITERS):
        raise ConfigError("--log-can", f"python-can's {type(probe).__name__} would open "
                                       f"{path} itself, unchecked: a FIFO there would block "
                                       f"it (use .asc, .blf or .log)")
    return type(probe)


class _CountingNetwork(canopen.Network):
    """canopen's Network, counting the frames it has put on the bus (every frame of ours goes
    through ``send_message``: SDO, NMT, PDO, SYNC), so that closing a traffic log can wait
    until the bus reader has handed all of them over."""

    sent = 0

    def send_message(self, can_id: int, data: bytes, remote: bool = False) -> None:
        super().send_message(can_id, data, remote)
        self.sent += 1


class CanDrive(Drive):
    """A CiA 402 drive in velocity mode (csv or pv) at one node of a CAN bus."""

    kind = "can"

    def __init__(self, settings: CanSettings, emulated_plant: CraneStepper | None = None) -> None:
        self.settings = settings
        self._emulated_plant = emulated_plant
        self._crane = None if emulated_plant is None else emulated_plant.params  # configured
        self.tx_dropped = 0  # ticks whose RPDO or SYNC could not be queued
        self._recorder: _Recorder | None = None
        self._network: _CountingNetwork | None = None
        self._node: canopen.RemoteNode | None = None
        self._emulator: DriveEmulator | None = None
        self._rpdo_cob_id: int | None = None
        self._fault: str | None = None
        self._drops_in_a_row = 0
        self._missing_in_a_row = 0
        self._virtual_time = False  # see use_virtual_time and _read
        self._operational_seen = False
        self._last_heartbeat = 0.0
        self._heartbeat_heard = threading.Event()
        self._last_setpoint = 0
        self._feedback = threading.Condition()
        self._syncs = 0  # SYNCs sent since enable; each is answered by one TPDO1 and one TPDO2
        self._status_frames = 0
        self._position_frames = 0
        self._status = 0
        self._velocity = 0
        self._position = 0
        self._deflection: int | None = None

    @classmethod
    def from_settings(cls, settings: Mapping[str, Any], *, period: float, key: str) -> CanDrive:
        can_settings = parse_can_settings(settings, period=period, key=key)
        emulator = can_settings.emulator
        plant = emulator.plant.stepper() if emulator is not None and emulator.in_process else None
        return cls(can_settings, plant)

    @property
    def emulator(self) -> DriveEmulator | None:
        """The in-process emulator (``emulator: {in_process: true}``) once enabled."""
        return self._emulator

    def describe(self) -> str:
        return self.settings.describe()

    @property
    def reports_sway(self) -> bool:
        """With ``sway_sensor``: TPDO2 carries the hook's deflection."""
        return self.settings.sway_sensor

    def hang(self, cable_length: float | None, payload_mass: float | None) -> None:
        """The in-process emulator's plant carries the configured crane at this cable length
        and payload (None: as configured); a real drive's crane is its own (nothing to do)."""
        if self._emulated_plant is not None and self._crane is not None:
            self._emulated_plant.rehang(hung(self._crane, cable_length, payload_mass))

    def residual_sway(self) -> float | None:
        """The emulated plant's residual sway (m) when the emulator runs in-process (its plant
        is then known to this process), else None: a real drive cannot know it."""
        return None if self._emulator is None else self._emulator.stepper.residual_sway()

    def record_traffic(self, path: str) -> None:
        """Record every frame on the bus to ``path`` with python-can's logger for its suffix
        (.asc, .blf, .log = candump, ...). Call before :meth:`enable`: the path is checked and
        the bus opened here, so that a log python-can cannot write, or a bus whose interface
        cannot hand back the frames we send, is refused (exit 2, naming ``--log-can``) before
        any drive of the job is enabled (a suffix whose writer opens the file itself too). The
        file itself is created (or truncated) at the first enable, holding the frames heard
        since the bus opened; a drive closed without being enabled leaves an existing file as
        it was, and writes what it heard to a new one."""
        if self.state is not DriveState.OPENED:
            raise DriveError("record_traffic must be called before enable")
        self._recorder = _Recorder(path, _check_log_path(path))
        self.connect()

    # -- enable ---------------------------------------------------------------------------------

    def _enable(self) -> None:
        if self._recorder is not None and not self._recorder.started:
            try:  # the first point after which the drive may move: the log's file is made
                self._recorder.start()
            except OSError as exc:
                raise ConfigError("--log-can", f"cannot write {self._recorder.path}: "
                                               f"{exc.strerror}") from None
        self._fault = None
        self._drops_in_a_row = self._missing_in_a_row = 0
        self._operational_seen = False
        self._configure()
        self._remote.nmt.state = "OPERATIONAL"
        try:
            self._power_up()
        except DriveError:
            self._remote.nmt.state = "STOPPED"  # the drive answered SDO: it hears this too
            raise
        self._prime_feedback()
        self._last_heartbeat = time.monotonic()

    def position_at_rest(self) -> float:
        """Position actual (0x6064) by SDO in NMT PRE-OPERATIONAL, before any power-up: the
        drive stays as it is (SWITCH ON DISABLED after boot), only its position is read.
        Never while enabled: PRE-OPERATIONAL would take the drive out of a move."""
        if self.enabled:
            raise DriveError(f"{self.settings.describe()}: position_at_rest while enabled")
        self.connect()
        s = self.settings
        self._remote.nmt.state = "PRE-OPERATIONAL"  # a drive left STOPPED answers no SDO
        try:
            counts = read_integer(self._remote.sdo, POSITION_ACTUAL)
        except SdoCommunicationError:
            raise self._no_answer() from None
        except SdoAbortedError as exc:
            raise DriveError(f"{s.describe()}: reading the position failed: {exc}") from None
        return counts / s.scale.counts_per_metre

    def _no_answer(self) -> DriveError:
        """The error for a node that answered no SDO (the first one asked of it)."""
        s = self.settings
        heard = "a heartbeat was seen earlier" if self._remote.nmt.timestamp else "no heartbeat"
        return DriveError(f"{s.describe()}: no drive answers at this node id (no SDO "
                          f"response within {s.sdo_timeout:g} s, {heard})")

    @property
    def _remote(self) -> canopen.RemoteNode:
        """The drive's node, once :meth:`_connect` has made it."""
        if self._node is None:
            raise DriveError(f"{self.settings.describe()}: used before the bus was opened")
        return self._node

    def _connect(self) -> None:
        """Open the bus and the canopen network (and start the in-process emulator)."""
        s = self.settings
        if self._emulated_plant is not None:
            self._emulator = emulator_for(s, self._emulated_plant)
            self._emulator.start()
        network = _CountingNetwork(self._open_bus())
        network.NOTIFIER_CYCLE = _NOTIFIER_CYCLE
        if self._recorder is not None:  # receiving our own frames too: canopen ignores them
            # canopen types its listener list by its own first entry; python-can's Notifier
            # takes any can.Listener
            network.listeners.append(self._recorder)  # type: ignore[arg-type]
        node = canopen.RemoteNode(s.node_id, s.eds)
        node.sdo.RESPONSE_TIMEOUT = s.sdo_timeout
        network.add_node(node)
        network.connect()
        node.nmt.add_heartbeat_callback(self._on_heartbeat)
        node.emcy.add_callback(self._on_emcy)
        self._network, self._node = network, node

    def _open_bus(self) -> can.BusABC:
        """Our connection to the bus; with a traffic log, one that hands back the frames we
        send (the recorder logs them as the bus hands them back, in bus order)."""
        s = self.settings
        try:
            return s.open_bus(receive_own_messages=self._recorder is not None)
        except OwnFramesRefused as exc:
            raise ConfigError("--log-can", f"the traffic log records the frames we send as the "
                                           f"bus hands them back, and {s.bus_name} cannot "
                                           f"({exc}): the log would miss our "
                                           f"half of the traffic") from None

    def _configure(self) -> None:
        """Pre-operational: heartbeat, presence, mode, cycle period, PDO mappings."""
        s, node = self.settings, self._remote
        node.nmt.state = "PRE-OPERATIONAL"
        self._heartbeat_heard.clear()
        try:
            write_integer(node.sdo, PRODUCER_HEARTBEAT_TIME, s.heartbeat_ms)
        except SdoCommunicationError:
            raise self._no_answer() from None
        except SdoAbortedError as exc:
            raise DriveError(f"{s.describe()}: heartbeat producer time (0x1017) refused: "
                             f"{exc}") from None
        if not self._heartbeat_heard.wait(s.heartbeat_timeout):
            raise DriveError(f"{s.describe()}: no heartbeat within {s.heartbeat_timeout:g} s "
                             f"after setting 0x1017 to {s.heartbeat_ms} ms")
        self._sdo_write(MODES_OF_OPERATION, s.mode, "modes of operation")
        self._sdo_write(COMMUNICATION_CYCLE_PERIOD, s.cycle_period_us, "cycle period")
        self._sdo_write(TARGET_VELOCITY, 0, "target velocity")
        try:
            self._rpdo_cob_id = self._map_pdo(node.rpdo, RPDO_COMMAND, RPDO_BASE).cob_id
            status, position = tpdo_layouts(s.sway_sensor)
            self._map_pdo(node.tpdo, status, TPDO_BASE).add_callback(self._on_status)
            self._map_pdo(node.tpdo, position, TPDO_BASE).add_callback(self._on_position)
        except (SdoCommunicationError, SdoAbortedError, KeyError) as exc:
            raise DriveError(f"{s.describe()}: PDO mapping failed: {exc}") from None

    def _map_pdo(self, pdos: canopen.pdo.PdoBase, layout: PdoLayout,
                 base: tuple[int, ...]) -> PdoMap:
        """Write one PDO's communication and mapping parameters by SDO (canopen's PdoMap)."""
        # canopen types PdoBase.map Optional; RPDO and TPDO set it when they are made.
        pdo = pdos.map[layout.number]  # type: ignore[index]
        pdo.clear()
        pdo.callbacks.clear()
        for entry in layout.entries:
            pdo.add_variable(entry.index, entry.subindex, entry.bits)
        pdo.cob_id = layout.cob_id(base, self.settings.node_id)
        pdo.trans_type = layout.transmission_type
        pdo.enabled = True
        pdo.save()
        return pdo

    def _power_up(self) -> None:
        """Controlword steps to OPERATION ENABLED, each awaited in the statusword."""
        s = self.settings
        state = self._read_state()
        for _ in range(_MAX_STEPS):
            if state is State.OPERATION_ENABLED:
                return
            if state is State.FAULT:
                if not s.fault_reset:
                    raise DriveError(f"{s.describe()}: drive is in FAULT (statusword "
                                     f"0x{self._status:04X}); set fault_reset: true to reset "
                                     f"it at enable")
                self._sdo_write(CONTROLWORD, 0, "controlword")  # bit 7 must rise
                state = self._command(Command.FAULT_RESET, "fault reset", state)
                continue
            step = step_towards_enabled(state)
            if step is None:  # NOT READY or FAULT REACTION: the drive moves on by itself
                state = self._await_change(state, "power-up")
                continue
            state = self._command(step[0], step[1], state)
        raise DriveError(f"{s.describe()}: no OPERATION ENABLED after {_MAX_STEPS} steps "
                         f"(now {state.value})")

    def _command(self, command: Command, name: str, state: State) -> State:
        self._sdo_write(CONTROLWORD, int(command), f"controlword ({name})")
        return self._await_change(state, name)

    def _await_change(self, state: State, name: str) -> State:
        deadline = time.monotonic() + self.settings.state_timeout
        while time.monotonic() < deadline:
            new_state = self._read_state()
            if new_state is not state:
                return new_state
            time.sleep(_POLL_INTERVAL)
        raise DriveError(f"{self.settings.describe()}: {name}: drive stayed in {state.value} "
                         f"(statusword 0x{self._status:04X}) for "
                         f"{self.settings.state_timeout:g} s")

    def _prime_feedback(self) -> None:
        """Read the feedback objects once by SDO, so that :meth:`read` has the position at
        rest before the first tick (the streamer starts the move from it)."""
        s, sdo = self.settings, self._remote.sdo
        try:
            velocity = read_integer(sdo, VELOCITY_ACTUAL)
            position = read_integer(sdo, POSITION_ACTUAL)
            deflection = read_integer(sdo, HOOK_DEFLECTION) if s.sway_sensor else None
        except (SdoCommunicationError, SdoAbortedError) as exc:
            raise DriveError(f"{s.describe()}: reading the actual values failed: {exc}") from None
        with self._feedback:
            self._velocity, self._position, self._deflection = velocity, position, deflection
            self._syncs = self._status_frames = self._position_frames = 0

    def _read_state(self) -> State:
        try:
            self._status = read_integer(self._remote.sdo, STATUSWORD)
            return decode_state(self._status)
        except (SdoCommunicationError, SdoAbortedError, UnknownStatus) as exc:
            raise DriveError(f"{self.settings.describe()}: statusword: {exc}") from None

    def _sdo_write(self, index: int, value: int, what: str) -> None:
        try:
            write_integer(self._remote.sdo, index, value)
        except (SdoCommunicationError, SdoAbortedError) as exc:
            raise DriveError(f"{self.settings.describe()}: SDO write of {what} "
                             f"(0x{index:04X} = {value}) failed: {exc}") from None

    # -- every tick -----------------------------------------------------------------------------

    def _write(self, velocity: float) -> None:
        """One RPDO (enable operation + target velocity), then one SYNC."""
        units = saturate_i32(velocity * self.settings.scale.velocity_per_mps)
        self._tick(Command.ENABLE_OPERATION, units)

    def _tick(self, controlword: int, units: int) -> None:
        payload = RPDO_COMMAND.payload.pack(controlword, units)
        self._last_setpoint = units
        if self._rpdo_cob_id is None:
            raise DriveError(f"{self.settings.describe()}: setpoint before the RPDO was mapped")
        if self._send(self._rpdo_cob_id, payload) and self._send(SYNC_COB_ID, b""):
            with self._feedback:
                self._syncs += 1
            self._drops_in_a_row = 0
            return
        self.tx_dropped += 1
        self._drops_in_a_row += 1  # reported at disable: nothing is logged on the tick path
        if self._drops_in_a_row >= self.settings.tx_drop_limit:
            self._set_fault(f"transmit queue full: {self._drops_in_a_row} ticks in a row "
                            f"could not be sent")

    def _send(self, cob_id: int, data: bytes) -> bool:
        """Queue one frame, retrying a full queue (ENOBUFS) for ``tx_retry_time``."""
        network = self._network
        if network is None:
            raise DriveError(f"{self.settings.describe()}: frame sent before the bus was opened")
        deadline = time.monotonic() + self.settings.tx_retry_time
        while True:
            try:
                network.send_message(cob_id, data)
                return True
            except can.CanOperationError:
                if time.monotonic() >= deadline:
                    return False
                time.sleep(_RETRY_INTERVAL)

    def use_virtual_time(self, virtual: bool) -> None:
        """Whether the coming move runs on virtual time: how long :meth:`_read` waits."""
        self._virtual_time = virtual

    def _read(self) -> Feedback | None:
        """This tick's feedback, or None if both TPDOs did not arrive within feedback_wait.

        On virtual time (:meth:`use_virtual_time`, ``--speed fast``) a tick has no wall-clock
        length, so the answer to the last SYNC is waited for as long as this drive gives the
        node to show it is alive, ``heartbeat_timeout``: a drive (or ``cfstream emulate``) in
        another process that the OS did not schedule within ``feedback_wait`` is not lost
        feedback there, and a loaded machine must not trip a fast run. Once a tick's TPDOs are
        missing, the next ticks wait ``feedback_wait`` again, so a node that stopped sending
        them trips after one long wait, not one per tick. In real time the wall-clock bound
        is the tick's own: a TPDO later than ``feedback_wait`` is lost feedback.
        """
        s = self.settings
        wait = s.feedback_wait
        if self._virtual_time and not self._missing_in_a_row:
            wait = max(wait, s.heartbeat_timeout)
        with self._feedback:
            arrived = self._feedback.wait_for(self._answered, wait)
            status, velocity, position = self._status, self._velocity, self._position
            deflection = self._deflection
        if not arrived:
            self._missing_in_a_row += 1
            if self.enabled and self._missing_in_a_row * s.period >= s.feedback_timeout:
                self._set_fault(f"no TPDO for {self._missing_in_a_row} ticks "
                                f"(feedback_timeout {s.feedback_timeout:g} s)")
            return None
        self._missing_in_a_row = 0
        return Feedback(
            position=position / s.scale.counts_per_metre,
            velocity=velocity / s.scale.velocity_per_mps,
            deflection=None if deflection is None else deflection / DEFLECTION_UNITS_PER_METRE,
            status=status,
        )

    @property
    def fault(self) -> str | None:
        if self._fault is None and self.enabled:
            silent = time.monotonic() - self._last_heartbeat
            if silent > self.settings.heartbeat_timeout:
                self._set_fault(f"no heartbeat for {silent:.3f} s (heartbeat_timeout "
                                f"{self.settings.heartbeat_timeout:g} s)")
        return self._fault

    def _set_fault(self, reason: str) -> bool:
        """Record (and log) ``reason`` as the fault unless one is recorded: the first stays.
        Whether this one was recorded."""
        if self._fault is not None:
            return False
        self._fault = f"{self.settings.describe()}: {reason}"
        logger.error("%s", self._fault)
        return True

    # -- callbacks from the bus reader thread ---------------------------------------------------

    def _on_heartbeat(self, nmt_state: int) -> None:
        self._last_heartbeat = time.monotonic()
        self._heartbeat_heard.set()
        if nmt_state == 5:
            self._operational_seen = True
        elif self.enabled and self._operational_seen:
            name = canopen.nmt.NMT_STATES.get(nmt_state, str(nmt_state))
            self._set_fault(f"node left NMT OPERATIONAL (heartbeat reports {name})")

    def _on_emcy(self, entry: EmcyError) -> None:
        if entry.code & 0xFF00 == 0:  # error reset / no error
            return
        reason = (f"EMCY 0x{entry.code:04X} ({entry.get_desc()}), error register "
                  f"0x{entry.register:02X}")
        if not self._set_fault(reason):  # a later EMCY is still worth a line of its own
            logger.error("%s: %s", self.settings.describe(), reason)

    def _on_status(self, pdo: PdoMap) -> None:
        status, velocity = self._unpack(pdo, 0)
        with self._feedback:
            self._status, self._velocity = status, velocity
            self._status_frames += 1
            self._feedback.notify_all()
        if not self.enabled:
            return
        if status & FAULT_BIT:
            self._set_fault(f"drive fault (statusword 0x{status:04X})")
            return
        try:
            state = decode_state(status)
        except UnknownStatus as exc:
            self._set_fault(str(exc))
            return
        if state is not State.OPERATION_ENABLED:
            self._set_fault(f"drive left OPERATION ENABLED: {state.value} "
                            f"(statusword 0x{status:04X})")

    def _on_position(self, pdo: PdoMap) -> None:
        values = self._unpack(pdo, 1)
        with self._feedback:
            self._position = values[0]
            self._deflection = values[1] if len(values) > 1 else None
            self._position_frames += 1
            self._feedback.notify_all()

    def _answered(self) -> bool:
        """Both TPDOs of the last SYNC are in. Counting frames, not watching for the next
        one, keeps a TPDO that arrives after its read gave up from passing for the next tick's
        (frames on a CAN bus arrive in order; a TPDO the drive never sends keeps read() at
        None until feedback_timeout makes it a fault)."""
        return self._status_frames >= self._syncs and self._position_frames >= self._syncs

    def _unpack(self, pdo: PdoMap, which: int) -> tuple[int, ...]:
        layout = tpdo_layouts(self.settings.sway_sensor)[which]
        return layout.payload.unpack_from(pdo.data)

    # -- disable --------------------------------------------------------------------------------

    def _disable(self) -> None:
        """Quick stop if still moving (keeping SYNC going while the drive ramps down), else
        disable operation; then NMT STOPPED. Best effort: a drive that does not answer is
        logged, not raised, so a controlled stop always completes."""
        if self.tx_dropped:
            logger.warning("%s: %d ticks dropped since the bus was opened (transmit queue full)",
                           self.settings.describe(), self.tx_dropped)
        try:
            if self._fault is None or "heartbeat" not in self._fault:
                self._stop_motion()
        except DriveError as exc:
            logger.warning("%s", exc)
        try:
            self._remote.nmt.state = "STOPPED"
        except can.CanError as exc:
            logger.warning("%s: NMT stop not sent: %s", self.settings.describe(), exc)

    def _stop_motion(self) -> None:
        state = self._read_state()
        if state is not State.OPERATION_ENABLED:
            return
        if self._last_setpoint == 0 and abs(self._velocity) <= 1:
            self._command(DISABLE_OPERATION, "disable operation", state)
            return
        deadline = time.monotonic() + self.settings.state_timeout
        while time.monotonic() < deadline:
            self._tick(Command.QUICK_STOP, 0)
            feedback = self._read()
            if feedback is not None and decode_state(feedback.status) not in (
                    State.OPERATION_ENABLED, State.QUICK_STOP_ACTIVE):
                return
            time.sleep(self.settings.period)
        raise DriveError(f"{self.settings.describe()}: quick stop did not complete within "
                         f"{self.settings.state_timeout:g} s")

    def _close(self) -> None:
        """Stop the bus reader (closing the traffic log), shut the bus down."""
        if self._network is not None:
            if self._recorder is not None and not self._recorder.started:
                self._recorder.start_if_new()  # closed before any enable
            if self._recorder is not None and self._recorder.started:
                # the reader may still hold our last frames
                missing = self._recorder.wait_for_own(self._network.sent, _LOG_FLUSH_TIMEOUT)
                if missing:
                    logger.warning("%s: the traffic log may lack the last %d frames sent",
                                   self.settings.describe(), missing)
            self._network.disconnect()  # stops the listeners, the recorder among them
            self._network = None
        self._recorder = None
        if self._emulator is not None:
            self._emulator.stop()
            self._emulator = None
