"""A CiA 402 velocity drive emulated on a CAN bus, with the crane of sim/ behind it.

A canopen ``LocalNode`` with the shipped EDS answers SDO, follows NMT and produces heartbeats;
this class adds what a drive does: the CiA 402 state machine on every controlword (by SDO or
RPDO), and at each SYNC in NMT OPERATIONAL it applies the RPDO received since the last SYNC,
holds the target velocity for exactly one communication cycle period (0x1006, written by the
master) through the crane plant, and sends the TPDOs the master mapped, filled from its object
dictionary. The plant's clock is the SYNC count, not the wall clock, so a run is reproducible
and matches the in-process plant driver tick for tick (up to the integer velocity units).

The target velocity moves the trolley only in OPERATION ENABLED; in QUICK STOP ACTIVE the drive
ramps to zero through the drive model's acceleration limit and then goes to SWITCH ON DISABLED
(quick stop option code 2); in every other state it brakes to zero the same way. Both velocity
modes (csv, pv) follow the target through the drive model: the emulator has no profile ramp of
its own beyond that limit.

Faults are injected on request and strike at a SYNC, each exercising one detection path:
``heartbeat`` stops the heartbeat, ``emcy`` sends one EMCY (0x4310, drive over-temperature)
and sets the error register, ``fault-bit`` takes the drive to FAULT, ``tpdo`` stops the TPDOs.
In-process, call :meth:`DriveEmulator.schedule`; over the bus (an emulator in another process),
write the delay in SYNCs to 0x2002 and the fault's code (:data:`FAULT_CODES`) to 0x2001 by
SDO. A fault armed but not yet struck waits for its SYNC, across master sessions (a test may
arm it before ``cfstream run`` starts).

One emulator process serves many master sessions, so a master starting over must find the drive
talking again: the master's NMT enter PRE-OPERATIONAL (the first thing it sends to start a
session, and never during one) ends a struck ``heartbeat`` or ``tpdo`` fault (the heartbeat
restarts at its 0x1017 time). The other two stay, being the drive's own condition rather than
its communication: ``fault-bit`` leaves the drive in FAULT, which a real drive keeps until a
fault reset (the master's ``fault_reset``, which exists for exactly this); ``emcy`` was one
frame, and the error register (0x1001) it set stays as the record a drive keeps, which no
master session trips on. NMT reset node clears every injected fault, armed or struck, as a power
cycle would (the trolley stays where it is: the plant is not reset).
"""

from __future__ import annotations

import enum
import logging
import threading
from collections.abc import Callable, Mapping
from typing import Any

import can
import canopen
from canopen.objectdictionary import ODVariable
from canopen.sdo import SdoAbortedError

from cfstream.drivers.can_config import CanSettings, Scale
from cfstream.drivers.cia402 import (
    COMMUNICATION_CYCLE_PERIOD,
    CONTROLWORD,
    DEFLECTION_UNITS_PER_METRE,
    ERROR_CODE,
    ERROR_REGISTER,
    FAULT_INJECTION,
    FAULT_INJECTION_DELAY,
    HOOK_DEFLECTION,
    MODES,
    MODES_OF_OPERATION,
    MODES_OF_OPERATION_DISPLAY,
    POSITION_ACTUAL,
    PRODUCER_HEARTBEAT_TIME,
    STATUSWORD,
    SYNC_COB_ID,
    TARGET_VELOCITY,
    VELOCITY_ACTUAL,
    State,
    encode_status,
    next_state,
    saturate_i32,
)
from cfstream.drivers.sdo import read_integer
from cfstream.sim.stepper import CraneStepper

logger = logging.getLogger(__name__)

#: EMCY sent by the ``emcy`` fault: 0x4310 excess temperature (drive); error register bits
#: 0 (generic) and 3 (temperature)
INJECTED_EMCY_CODE = 0x4310
INJECTED_ERROR_REGISTER = 0x09
#: error code (0x603F) reported in FAULT after the ``fault-bit`` fault: 0x5530 hardware
INJECTED_FAULT_CODE = 0x5530
#: abort code of an SDO write with a value outside the allowed range
_ABORT_VALUE_RANGE = 0x06090030
#: receive poll interval of the emulator's bus reader thread (s): bounds the time to stop
_NOTIFIER_CYCLE = 0.05
#: |velocity| below which a quick stop counts as complete (m/s)
_STOPPED = 1e-9
#: NMT command specifier "enter PRE-OPERATIONAL": a master starting a session
_NMT_ENTER_PRE_OPERATIONAL = 0x80


class Fault(enum.Enum):
    """Faults the emulator can inject."""

    HEARTBEAT = "heartbeat"
    EMCY = "emcy"
    FAULT_BIT = "fault-bit"
    TPDO = "tpdo"


#: the value written to 0x2001 (fault injection) for each fault
FAULT_CODES = {Fault.HEARTBEAT: 1, Fault.EMCY: 2, Fault.FAULT_BIT: 3, Fault.TPDO: 4}
_FAULTS_BY_CODE = {code: fault for fault, code in FAULT_CODES.items()}


class DriveEmulator:
    """A CiA 402 slave on ``bus`` at ``node_id``, the crane plant ``stepper`` behind it.

    Parameters
    ----------
    bus : can.BusABC
        The emulator's own connection to the bus (closed by :meth:`stop`).
    node_id : int
        CANopen node id (1-127).
    scale : Scale
        SI <-> drive units, the same as the master's.
    stepper : CraneStepper
        The plant, advanced one communication cycle per SYNC.
    eds : str
        The object dictionary (EDS file).
    """

    def __init__(self, bus: can.BusABC, node_id: int, scale: Scale, stepper: CraneStepper,
                 eds: str) -> None:
        self.scale = scale
        self.stepper = stepper
        self.network = canopen.Network(bus)
        self.network.NOTIFIER_CYCLE = _NOTIFIER_CYCLE
        self.node = canopen.LocalNode(node_id, eds)
        self.network.add_node(self.node)
        self.node.add_read_callback(self._on_read)
        self.node.add_write_callback(self._on_write)
        self.network.subscribe(SYNC_COB_ID, self._on_sync)
        self.network.subscribe(0, self._on_nmt)  # after the node's own NMT handler
        self.state = State.NOT_READY_TO_SWITCH_ON
        self.syncs = 0  # SYNCs handled in NMT OPERATIONAL
        self._lock = threading.Lock()
        self._controlword = 0
        self._target = 0  # drive velocity units
        self._error_code = 0
        self._error_register = 0
        self._scheduled: dict[int, Fault] = {}
        self._tpdos_dropped = False
        self._heartbeat_stopped = False
        self._pdos_active = False
        self._live = self._live_values()

    # -- life cycle -----------------------------------------------------------------------------

    def start(self) -> None:
        """Connect, boot (boot-up message), enter PRE-OPERATIONAL (heartbeat starts)."""
        self.network.connect()
        self._boot()

    def stop(self) -> None:
        """Stop heartbeats and the bus reader, and close the bus."""
        self.node.nmt.stop_heartbeat()
        self.network.disconnect()

    def __enter__(self) -> DriveEmulator:
        self.start()
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.stop()

    # -- fault injection ------------------------------------------------------------------------

    def schedule(self, fault: Fault, after_syncs: int) -> None:
        """Inject ``fault`` at the ``after_syncs``-th SYNC from now (counted in OPERATIONAL)."""
        with self._lock:
            self._scheduled[self.syncs + max(1, after_syncs)] = fault

    # -- NMT ------------------------------------------------------------------------------------

    def _boot(self) -> None:
        self.node.data_store.clear()
        with self._lock:
            self._scheduled.clear()
        self._tpdos_dropped = self._heartbeat_stopped = False
        self._error_code = self._error_register = 0
        self._pdos_active = False
        self.state = State.SWITCH_ON_DISABLED  # transitions 0 and 1: self-test passed
        self._controlword = self._target = 0
        self.node.nmt.state = "INITIALISING"  # sends the boot-up message
        self.node.nmt.state = "PRE-OPERATIONAL"  # starts the heartbeat (0x1017)

    def _on_nmt(self, can_id: int, data: bytearray, timestamp: float) -> None:
        if data[0] == _NMT_ENTER_PRE_OPERATIONAL and data[1] in (0, self.node.id):
            self._end_communication_faults()
        nmt_state = self.node.nmt.state
        if nmt_state == "INITIALISING":  # reset node / reset communication
            self._boot()
        elif nmt_state == "OPERATIONAL" and not self._pdos_active:
            self.node.rpdo.read()  # the mappings the master wrote by SDO
            self.node.tpdo.read()
            self._pdos_active = True
        elif nmt_state != "OPERATIONAL":
            self._pdos_active = False
            if self.state in (State.OPERATION_ENABLED, State.QUICK_STOP_ACTIVE):
                self.state = State.SWITCH_ON_DISABLED  # lost the master: power off the motor
        if self._heartbeat_stopped:
            self.node.nmt.stop_heartbeat()

    def _end_communication_faults(self) -> None:
        """A master starts over: a struck ``heartbeat`` or ``tpdo`` fault ends (see the module
        docstring for why only these)."""
        self._tpdos_dropped = False
        if self._heartbeat_stopped:
            self._heartbeat_stopped = False
            self.node.nmt.start_heartbeat(read_integer(self.node.sdo, PRODUCER_HEARTBEAT_TIME))

    # -- object dictionary ----------------------------------------------------------------------

    def _live_values(self) -> dict[int, Callable[[], int]]:
        """The objects computed from the drive's state when read (SDO or TPDO)."""
        scale, plant = self.scale, self.stepper
        return {
            STATUSWORD: lambda: encode_status(self.state),
            MODES_OF_OPERATION_DISPLAY: self._mode,
            VELOCITY_ACTUAL: lambda: saturate_i32(plant.velocity * scale.velocity_per_mps),
            POSITION_ACTUAL: lambda: saturate_i32(plant.position * scale.counts_per_metre),
            HOOK_DEFLECTION: lambda: saturate_i32(plant.deflection * DEFLECTION_UNITS_PER_METRE),
            ERROR_CODE: lambda: self._error_code,
            ERROR_REGISTER: lambda: self._error_register,
            TARGET_VELOCITY: lambda: self._target,
        }

    def _on_read(self, index: int, subindex: int, od: Any) -> int | None:
        value = self._live.get(index)
        return None if value is None else value()

    def _on_write(self, index: int, subindex: int, od: Any, data: bytes) -> None:
        if index == MODES_OF_OPERATION:
            mode = od.decode_raw(data)
            if mode not in MODES.values():
                raise SdoAbortedError(_ABORT_VALUE_RANGE)
        elif index == CONTROLWORD:
            self._apply_controlword(od.decode_raw(data))
        elif index == TARGET_VELOCITY:
            self._target = od.decode_raw(data)
        elif index == FAULT_INJECTION:
            fault = _FAULTS_BY_CODE.get(od.decode_raw(data))
            if fault is None:
                raise SdoAbortedError(_ABORT_VALUE_RANGE)
            self.schedule(fault, read_integer(self.node.sdo, FAULT_INJECTION_DELAY))

    def _mode(self) -> int:
        stored = self.node.data_store.get(MODES_OF_OPERATION, {}).get(0)
        if not stored:
            return 0
        variable = self.node.object_dictionary[MODES_OF_OPERATION]
        if not isinstance(variable, ODVariable):
            raise TypeError(f"object 0x{MODES_OF_OPERATION:04X} is not a variable in the EDS")
        return int(variable.decode_raw(stored))

    def _apply_controlword(self, controlword: int) -> None:
        new_state = next_state(self.state, controlword, self._controlword)
        if new_state is not self.state:
            logger.debug("node %d: %s -> %s (controlword 0x%04X)", self.node.id,
                         self.state.value, new_state.value, controlword)
            if self.state is State.FAULT:
                self._error_code = self._error_register = 0
        self.state = new_state
        self._controlword = controlword

    # -- the cycle ------------------------------------------------------------------------------

    def _on_sync(self, can_id: int, data: bytearray, timestamp: float) -> None:
        if not self._pdos_active:
            return
        self.syncs += 1
        self._apply_faults()
        # canopen types PdoBase.map Optional; RPDO and TPDO set it when they are made.
        for rpdo in self.node.rpdo.map.values():  # type: ignore[union-attr]
            if rpdo.enabled and rpdo.is_received:  # takes effect at this SYNC
                rpdo.is_received = False
                for variable in rpdo.map:
                    self.node.set_data(variable.index, variable.subindex, variable.get_data())
        self._advance_plant()
        if self._tpdos_dropped:
            return
        for tpdo in self.node.tpdo.map.values():  # type: ignore[union-attr]  # (as above)
            if tpdo.enabled and tpdo.trans_type is not None and tpdo.trans_type <= 240:
                for variable in tpdo.map:
                    variable.set_data(self.node.get_data(variable.index, variable.subindex))
                tpdo.transmit()

    def _advance_plant(self) -> None:
        cycle_us = read_integer(self.node.sdo, COMMUNICATION_CYCLE_PERIOD)
        if cycle_us == 0:
            logger.warning("node %d: SYNC without a communication cycle period (0x1006 = 0): "
                           "the plant does not move", self.node.id)
            return
        following = self.state is State.OPERATION_ENABLED and self._mode() in MODES.values()
        setpoint = self._target / self.scale.velocity_per_mps if following else 0.0
        self.stepper.advance(setpoint, cycle_us * 1e-6)
        if self.state is State.QUICK_STOP_ACTIVE and abs(self.stepper.velocity) <= _STOPPED:
            self.state = State.SWITCH_ON_DISABLED  # transition 12 (quick stop option code 2)
        elif self.state is State.FAULT_REACTION_ACTIVE:
            self.state = State.FAULT  # transition 14

    def _apply_faults(self) -> None:
        with self._lock:
            fault = self._scheduled.pop(self.syncs, None)
        if fault is None:
            return
        logger.info("node %d: injecting fault %s at SYNC %d", self.node.id, fault.value,
                    self.syncs)
        if fault is Fault.HEARTBEAT:
            self._heartbeat_stopped = True
            self.node.nmt.stop_heartbeat()
        elif fault is Fault.EMCY:
            self._error_register = INJECTED_ERROR_REGISTER
            self.node.emcy.send(INJECTED_EMCY_CODE, INJECTED_ERROR_REGISTER)
        elif fault is Fault.FAULT_BIT:
            self._error_code = INJECTED_FAULT_CODE
            self.state = State.FAULT_REACTION_ACTIVE  # transition 13
        else:
            self._tpdos_dropped = True


def plant_stepper(plant: Mapping[str, Any], *, period: float, key: str) -> CraneStepper:
    """The crane plant described by ``plant`` (the plant drive's keys: crane, accel_limit, ...),
    validated by the plant drive itself so that both drivers build the same plant from the
    same words; errors name ``key``."""
    from cfstream.drivers.plant import PlantDrive

    return PlantDrive.from_settings(plant, period=period, key=key).stepper


def emulator_for(settings: CanSettings, stepper: CraneStepper) -> DriveEmulator:
    """An emulator for the drive ``settings`` describe, on its own connection to that bus."""
    return DriveEmulator(settings.open_bus(), settings.node_id, settings.scale, stepper,
                         settings.eds)
