"""CiA 402 (CANopen drives and motion control): object indices, the power state machine, PDOs.

Protocol only, no transport: the CAN driver (master side) and the drive emulator (slave side)
both use these names and pure functions, so the two ends cannot drift apart. The state machine
follows CiA 402-2 (states decoded from statusword bits 0-3, 5, 6; commands in controlword bits
0-3 and 7).
"""

from __future__ import annotations

import enum
import struct
from dataclasses import dataclass

# Object dictionary indices (CiA 301 communication area, CiA 402 device profile).
ERROR_REGISTER = 0x1001
COMMUNICATION_CYCLE_PERIOD = 0x1006  # us; the emulator advances its plant by this per SYNC
PRODUCER_HEARTBEAT_TIME = 0x1017  # ms
HOOK_DEFLECTION = 0x2000  # manufacturer-specific (the emulator's sway sensor), micrometres
FAULT_INJECTION = 0x2001  # manufacturer-specific test tool of the emulator: fault code
FAULT_INJECTION_DELAY = 0x2002  # SYNCs from that write until the fault strikes
ERROR_CODE = 0x603F
CONTROLWORD = 0x6040
STATUSWORD = 0x6041
MODES_OF_OPERATION = 0x6060
MODES_OF_OPERATION_DISPLAY = 0x6061
POSITION_ACTUAL = 0x6064
VELOCITY_ACTUAL = 0x606C
TARGET_VELOCITY = 0x60FF

# Function codes of the CANopen predefined connection set (COB-ID = code + node id).
SYNC_COB_ID = 0x080
TPDO_BASE = (0x180, 0x280, 0x380, 0x480)
RPDO_BASE = (0x200, 0x300, 0x400, 0x500)

#: modes of operation (0x6060) by config name
MODES = {"pv": 3, "csv": 9}


class Command(enum.IntEnum):
    """Controlword values of the CiA 402 device control commands."""

    DISABLE_VOLTAGE = 0x0000
    QUICK_STOP = 0x0002
    SHUTDOWN = 0x0006
    SWITCH_ON = 0x0007  # also "disable operation" from OPERATION ENABLED
    ENABLE_OPERATION = 0x000F
    FAULT_RESET = 0x0080  # acts on the rising edge of bit 7


DISABLE_OPERATION = Command.SWITCH_ON


class State(enum.Enum):
    """The power drive system states of CiA 402-2 (with their display names)."""

    NOT_READY_TO_SWITCH_ON = "NOT READY TO SWITCH ON"
    SWITCH_ON_DISABLED = "SWITCH ON DISABLED"
    READY_TO_SWITCH_ON = "READY TO SWITCH ON"
    SWITCHED_ON = "SWITCHED ON"
    OPERATION_ENABLED = "OPERATION ENABLED"
    QUICK_STOP_ACTIVE = "QUICK STOP ACTIVE"
    FAULT_REACTION_ACTIVE = "FAULT REACTION ACTIVE"
    FAULT = "FAULT"


# (mask, value, state): statusword bits 0-3 ready/switched on/enabled/fault, 5 quick stop
# (active low), 6 switch on disabled. The first matching row wins.
_STATUS_TABLE = (
    (0x4F, 0x00, State.NOT_READY_TO_SWITCH_ON),
    (0x4F, 0x40, State.SWITCH_ON_DISABLED),
    (0x6F, 0x21, State.READY_TO_SWITCH_ON),
    (0x6F, 0x23, State.SWITCHED_ON),
    (0x6F, 0x27, State.OPERATION_ENABLED),
    (0x6F, 0x07, State.QUICK_STOP_ACTIVE),
    (0x4F, 0x0F, State.FAULT_REACTION_ACTIVE),
    (0x4F, 0x08, State.FAULT),
)

#: statusword bit 3: fault (set in FAULT and FAULT REACTION ACTIVE)
FAULT_BIT = 0x0008
#: statusword bit 4: voltage enabled; bit 9: remote (controlword is obeyed); bit 10: target reached
VOLTAGE_ENABLED_BIT = 0x0010
REMOTE_BIT = 0x0200
TARGET_REACHED_BIT = 0x0400

_STATE_BITS = {
    State.NOT_READY_TO_SWITCH_ON: 0x00,
    State.SWITCH_ON_DISABLED: 0x40,
    State.READY_TO_SWITCH_ON: 0x21,
    State.SWITCHED_ON: 0x23,
    State.OPERATION_ENABLED: 0x27,
    State.QUICK_STOP_ACTIVE: 0x07,
    State.FAULT_REACTION_ACTIVE: 0x0F,
    State.FAULT: 0x08,
}


class UnknownStatus(ValueError):
    """A statusword that matches no CiA 402 state (a non-conforming drive)."""


def decode_state(statusword: int) -> State:
    """The drive state a statusword reports.

    >>> decode_state(0x0237)
    <State.OPERATION_ENABLED: 'OPERATION ENABLED'>
    """
    for mask, value, state in _STATUS_TABLE:
        if statusword & mask == value:
            return state
    raise UnknownStatus(f"statusword 0x{statusword:04X} matches no CiA 402 state")


def encode_status(state: State, *, target_reached: bool = False) -> int:
    """The statusword a drive in ``state`` reports (remote bit set; voltage while powered)."""
    word = _STATE_BITS[state] | REMOTE_BIT
    if state in (State.SWITCHED_ON, State.OPERATION_ENABLED, State.QUICK_STOP_ACTIVE):
        word |= VOLTAGE_ENABLED_BIT
    if target_reached:
        word |= TARGET_REACHED_BIT
    return word


def _is(controlword: int, mask: int, value: int) -> bool:
    return controlword & mask == value


def next_state(state: State, controlword: int, previous_controlword: int = 0) -> State:
    """The slave's state after receiving ``controlword`` in ``state`` (CiA 402-2 transitions).

    Automatic transitions (0, 1 after power-up; 14 after a fault reaction; 12 after a quick
    stop completes) are the emulator's business; this function handles the commanded ones.
    ``previous_controlword`` detects the rising edge of the fault reset bit (transition 15).
    """
    disable_voltage = _is(controlword, 0x82, 0x00)
    quick_stop = _is(controlword, 0x86, 0x02)
    shutdown = _is(controlword, 0x87, 0x06)
    switch_on = _is(controlword, 0x8F, 0x07)
    enable = _is(controlword, 0x8F, 0x0F)
    if state is State.FAULT:
        rising_reset = controlword & 0x80 and not previous_controlword & 0x80
        return State.SWITCH_ON_DISABLED if rising_reset else state  # 15
    if state is State.SWITCH_ON_DISABLED:
        return State.READY_TO_SWITCH_ON if shutdown else state  # 2
    if disable_voltage or (quick_stop and state in (State.READY_TO_SWITCH_ON,
                                                    State.SWITCHED_ON)):
        if state in (State.READY_TO_SWITCH_ON, State.SWITCHED_ON, State.OPERATION_ENABLED,
                     State.QUICK_STOP_ACTIVE):
            return State.SWITCH_ON_DISABLED  # 7, 10, 9, 12
        return state
    if state is State.READY_TO_SWITCH_ON:
        if switch_on:
            return State.SWITCHED_ON  # 3
        return State.OPERATION_ENABLED if enable else state  # 3 + 4
    if state is State.SWITCHED_ON:
        if shutdown:
            return State.READY_TO_SWITCH_ON  # 6
        return State.OPERATION_ENABLED if enable else state  # 4
    if state is State.OPERATION_ENABLED:
        if quick_stop:
            return State.QUICK_STOP_ACTIVE  # 11
        if shutdown:
            return State.READY_TO_SWITCH_ON  # 8
        return State.SWITCHED_ON if switch_on else state  # 5
    if state is State.QUICK_STOP_ACTIVE and enable:
        return State.OPERATION_ENABLED  # 16
    return state


#: master side: the command that moves a drive one step towards OPERATION ENABLED, and its name
_TOWARDS_ENABLED = {
    State.SWITCH_ON_DISABLED: (Command.SHUTDOWN, "shutdown"),
    State.READY_TO_SWITCH_ON: (Command.SWITCH_ON, "switch on"),
    State.SWITCHED_ON: (Command.ENABLE_OPERATION, "enable operation"),
    State.QUICK_STOP_ACTIVE: (Command.DISABLE_VOLTAGE, "disable voltage"),
}


def step_towards_enabled(state: State) -> tuple[Command, str] | None:
    """The controlword to send next on the way to OPERATION ENABLED, with its name.

    None when no command helps: already enabled, or a state the drive must leave by itself
    (NOT READY, FAULT REACTION) or by a fault reset (FAULT, which needs an explicit request).
    """
    return _TOWARDS_ENABLED.get(state)


@dataclass(frozen=True)
class PdoEntry:
    """One object mapped into a PDO: index, subindex and width in bits."""

    index: int
    subindex: int
    bits: int

    @property
    def mapping_value(self) -> int:
        """The 32-bit value written to a PDO mapping parameter (index, subindex, length)."""
        return self.index << 16 | self.subindex << 8 | self.bits


@dataclass(frozen=True)
class PdoLayout:
    """One PDO: its number (1-4), the mapped objects in order, and the payload's struct.

    Transmission type 1 (synchronous, every SYNC) for both directions: an RPDO takes effect at
    the next SYNC, a TPDO is sent after each SYNC.
    """

    number: int
    entries: tuple[PdoEntry, ...]
    payload: struct.Struct
    transmission_type: int = 1

    def cob_id(self, base: tuple[int, ...], node_id: int) -> int:
        """COB-ID in the predefined connection set (``base`` is RPDO_BASE or TPDO_BASE)."""
        return base[self.number - 1] + node_id


#: controlword (u16) + target velocity (i32), little endian: 6 bytes
RPDO_COMMAND = PdoLayout(1, (PdoEntry(CONTROLWORD, 0, 16), PdoEntry(TARGET_VELOCITY, 0, 32)),
                         struct.Struct("<Hi"))
#: statusword (u16) + velocity actual (i32): 6 bytes
TPDO_STATUS = PdoLayout(1, (PdoEntry(STATUSWORD, 0, 16), PdoEntry(VELOCITY_ACTUAL, 0, 32)),
                        struct.Struct("<Hi"))
#: position actual (i32): 4 bytes
TPDO_POSITION = PdoLayout(2, (PdoEntry(POSITION_ACTUAL, 0, 32),), struct.Struct("<i"))
#: position actual (i32) + hook deflection (i32, um) for a drive with a sway sensor: 8 bytes
TPDO_POSITION_SWAY = PdoLayout(
    2, (PdoEntry(POSITION_ACTUAL, 0, 32), PdoEntry(HOOK_DEFLECTION, 0, 32)), struct.Struct("<ii"))

#: hook deflection object units per metre (micrometres)
DEFLECTION_UNITS_PER_METRE = 1_000_000


def tpdo_layouts(sway_sensor: bool) -> tuple[PdoLayout, PdoLayout]:
    """The two feedback TPDOs, the second with the hook deflection when a sway sensor is used."""
    return TPDO_STATUS, TPDO_POSITION_SWAY if sway_sensor else TPDO_POSITION


def saturate_i32(value: float) -> int:
    """Round to the nearest INTEGER32, clamped to its range (a setpoint never wraps around)."""
    return max(-(2**31), min(2**31 - 1, round(value)))
