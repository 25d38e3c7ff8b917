"""A node's integer objects through canopen's SDO, as integers.

canopen types an object dictionary entry as a variable, an array or a record, and a
variable's value as any of its data types; the CiA 402 objects the master and the emulator
read and write are integer variables of the EDS, and these say so where they are used.
"""

from __future__ import annotations

from canopen.sdo.base import SdoBase, SdoVariable


def _variable(sdo: SdoBase, index: int) -> SdoVariable:
    variable = sdo[index]
    if not isinstance(variable, SdoVariable):
        raise TypeError(f"object 0x{index:04X} is not a variable in the EDS")
    return variable


def read_integer(sdo: SdoBase, index: int) -> int:
    """The value of object ``index`` (SdoCommunicationError, SdoAbortedError as canopen's)."""
    return int(_variable(sdo, index).raw)


def write_integer(sdo: SdoBase, index: int, value: int) -> None:
    """Set object ``index`` to ``value`` (the errors as canopen's)."""
    _variable(sdo, index).raw = value
