"""CiA 402 protocol pieces: statusword decoding, the state machine, PDO layouts."""

from __future__ import annotations

import struct

import pytest
from hypothesis import given
from hypothesis import strategies as st

from cfstream.drivers.cia402 import (
    RPDO_COMMAND,
    TPDO_POSITION_SWAY,
    TPDO_STATUS,
    Command,
    State,
    UnknownStatus,
    decode_state,
    encode_status,
    next_state,
    saturate_i32,
    step_towards_enabled,
)

# CiA 402-2 Table "State coding": statusword bits 6,5,3,2,1,0 per state ('x' = don't care),
# written out from the standard independently of the module's mask table.
CODING = {
    State.NOT_READY_TO_SWITCH_ON: "0x0000",
    State.SWITCH_ON_DISABLED: "1x0000",
    State.READY_TO_SWITCH_ON: "010001",
    State.SWITCHED_ON: "010011",
    State.OPERATION_ENABLED: "010111",
    State.QUICK_STOP_ACTIVE: "000111",
    State.FAULT_REACTION_ACTIVE: "0x1111",
    State.FAULT: "0x1000",
}
BITS = (6, 5, 3, 2, 1, 0)


def matches(word: int, coding: str) -> bool:
    return all(c == "x" or ((word >> bit) & 1) == int(c) for bit, c in zip(BITS, coding,
                                                                               strict=True))


@given(st.integers(min_value=0, max_value=0xFFFF))
def test_decode_agrees_with_the_standard_coding(word):
    expected = [state for state, coding in CODING.items() if matches(word, coding)]
    if not expected:
        with pytest.raises(UnknownStatus):
            decode_state(word)
    else:
        assert decode_state(word) is expected[0]


@pytest.mark.parametrize("state", list(State))
@pytest.mark.parametrize("target_reached", [False, True])
def test_encode_then_decode_is_the_identity(state, target_reached):
    word = encode_status(state, target_reached=target_reached)
    assert decode_state(word) is state
    assert word & 0x0200  # remote: the drive obeys the controlword
    assert bool(word & 0x0400) is target_reached


def test_the_master_walk_reaches_operation_enabled_in_three_steps():
    state, names = State.SWITCH_ON_DISABLED, []
    while (step := step_towards_enabled(state)) is not None:
        command, name = step
        names.append(name)
        state = next_state(state, command)
    assert state is State.OPERATION_ENABLED
    assert names == ["shutdown", "switch on", "enable operation"]


@pytest.mark.parametrize(("state", "controlword", "expected"), [
    (State.SWITCH_ON_DISABLED, 0x06, State.READY_TO_SWITCH_ON),      # 2
    (State.READY_TO_SWITCH_ON, 0x07, State.SWITCHED_ON),             # 3
    (State.READY_TO_SWITCH_ON, 0x0F, State.OPERATION_ENABLED),       # 3 + 4
    (State.SWITCHED_ON, 0x0F, State.OPERATION_ENABLED),              # 4
    (State.OPERATION_ENABLED, 0x07, State.SWITCHED_ON),              # 5
    (State.SWITCHED_ON, 0x06, State.READY_TO_SWITCH_ON),             # 6
    (State.READY_TO_SWITCH_ON, 0x02, State.SWITCH_ON_DISABLED),      # 7
    (State.OPERATION_ENABLED, 0x06, State.READY_TO_SWITCH_ON),       # 8
    (State.OPERATION_ENABLED, 0x00, State.SWITCH_ON_DISABLED),       # 9
    (State.SWITCHED_ON, 0x02, State.SWITCH_ON_DISABLED),             # 10
    (State.OPERATION_ENABLED, 0x02, State.QUICK_STOP_ACTIVE),        # 11
    (State.QUICK_STOP_ACTIVE, 0x00, State.SWITCH_ON_DISABLED),       # 12
    (State.QUICK_STOP_ACTIVE, 0x02, State.QUICK_STOP_ACTIVE),        # stays
    (State.QUICK_STOP_ACTIVE, 0x0F, State.OPERATION_ENABLED),        # 16
    (State.SWITCH_ON_DISABLED, 0x0F, State.SWITCH_ON_DISABLED),      # no shortcut
    (State.FAULT, 0x0F, State.FAULT),                                # only a reset leaves
])
def test_commanded_transitions(state, controlword, expected):
    assert next_state(state, controlword) is expected


def test_fault_reset_acts_on_the_rising_edge_only():
    assert next_state(State.FAULT, Command.FAULT_RESET, 0x00) is State.SWITCH_ON_DISABLED
    assert next_state(State.FAULT, Command.FAULT_RESET, Command.FAULT_RESET) is State.FAULT


def test_pdo_layouts_fit_a_frame_and_map_what_the_issue_names():
    assert RPDO_COMMAND.payload.size == 6 and TPDO_STATUS.payload.size == 6
    assert TPDO_POSITION_SWAY.payload.size == 8
    assert [e.mapping_value for e in RPDO_COMMAND.entries] == [0x60400010, 0x60FF0020]
    assert [e.mapping_value for e in TPDO_STATUS.entries] == [0x60410010, 0x606C0020]
    assert sum(e.bits for e in TPDO_POSITION_SWAY.entries) == 8 * TPDO_POSITION_SWAY.payload.size
    assert RPDO_COMMAND.payload.pack(0x0F, -2) == struct.pack("<HI", 0x0F, 2**32 - 2)


@given(st.floats(allow_nan=False, allow_infinity=False, width=64))
def test_saturate_never_wraps(value):
    result = saturate_i32(value)
    assert -(2**31) <= result <= 2**31 - 1
    if abs(value) < 2**31 - 1:
        assert abs(result - value) <= 0.5
    else:
        assert (result > 0) == (value > 0)
