"""CANopen (CiA 301) and its drive profile (CiA 402), as data both ends share: the driver
(drivers/cia402_drive.py) and the simulated drive (sim/cia402_drive.py) read the same tables,
so the two cannot drift apart.

- The drive's state machine as one table: the statusword patterns that name a state, the
  transitions a controlword command makes, and the command a master sends to move a drive
  one step toward the state it wants. Stepping it never blocks: one step a cycle.
- The process-data objects rtctl maps, by name, and codecs for a PDO built once from the
  mapping read back from the drive (a struct of its entries, in order).
- The service COB-IDs, NMT commands and states, and the error and SDO abort codes in words.

Facts from CiA 301 and CiA 402; where the drives differ, the driver reads what the drive says.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from enum import IntEnum
from typing import Final

from rtctl.errors import ProtocolError

# -- services (CiA 301): COB-ID = function code + node id ------------------------------------------
NMT_ID: Final = 0x000
SYNC_ID: Final = 0x080
EMCY_BASE: Final = 0x080
TPDO_BASE: Final = (0x180, 0x280, 0x380, 0x480)
RPDO_BASE: Final = (0x200, 0x300, 0x400, 0x500)
SDO_TX_BASE: Final = 0x580  # the drive's answers
SDO_RX_BASE: Final = 0x600  # requests to the drive
HEARTBEAT_BASE: Final = 0x700
COB_INVALID: Final = 1 << 31  # a PDO's COB-ID with this bit: the PDO does not exist (off)
COB_NO_RTR: Final = 1 << 30
SYNCHRONOUS: Final = 1  # transmission type: every SYNC

# NMT commands (byte 0 of a frame to 0x000) and states (a heartbeat's byte)
NMT_START: Final = 0x01
NMT_STOP: Final = 0x02
NMT_PRE_OPERATIONAL: Final = 0x80
NMT_RESET_NODE: Final = 0x81
NMT_RESET_COMMUNICATION: Final = 0x82
BOOTUP: Final = 0x00
STOPPED: Final = 0x04
OPERATIONAL: Final = 0x05
PRE_OPERATIONAL: Final = 0x7F
NMT_STATE_NAMES: Final = {
    BOOTUP: "boot-up",
    STOPPED: "stopped",
    OPERATIONAL: "operational",
    PRE_OPERATIONAL: "pre-operational",
}

DEVICE_PROFILE: Final = 402  # 0x1000's low 16 bits
MODE_CST: Final = 10  # cyclic synchronous torque (0x6060 / 0x6061; bit 9 of 0x6502)
MODE_NAMES: Final = {
    1: "profile position",
    3: "profile velocity",
    4: "profile torque",
    6: "homing",
    7: "interpolated position",
    8: "cyclic synchronous position",
    9: "cyclic synchronous velocity",
    10: "cyclic synchronous torque",
}


def supported_modes(bits: int) -> list[int]:
    """The modes 0x6502 names (bit n−1 for mode n)."""
    return [mode for mode in MODE_NAMES if bits & (1 << (mode - 1))]


# -- the drive's state machine (CiA 402) ----------------------------------------------------------
class State(IntEnum):
    NOT_READY_TO_SWITCH_ON = 0
    SWITCH_ON_DISABLED = 1
    READY_TO_SWITCH_ON = 2
    SWITCHED_ON = 3
    OPERATION_ENABLED = 4
    QUICK_STOP_ACTIVE = 5
    FAULT_REACTION_ACTIVE = 6
    FAULT = 7


# The statusword patterns: (mask, value, state), tried in order.
STATUS_PATTERNS: Final = (
    (0x4F, 0x00, State.NOT_READY_TO_SWITCH_ON),
    (0x4F, 0x40, State.SWITCH_ON_DISABLED),
    (0x6F, 0x21, State.READY_TO_SWITCH_ON),
    (0x6F, 0x23, State.SWITCHED_ON),
    (0x6F, 0x27, State.OPERATION_ENABLED),
    (0x6F, 0x07, State.QUICK_STOP_ACTIVE),
    (0x4F, 0x0F, State.FAULT_REACTION_ACTIVE),
    (0x4F, 0x08, State.FAULT),
)
# What a drive in each state reports (bit 4, voltage enabled, set where power is on; bit 5,
# quick stop, high except in quick stop active: the patterns above leave them free).
STATUSWORD: Final = {
    State.NOT_READY_TO_SWITCH_ON: 0x0000,
    State.SWITCH_ON_DISABLED: 0x0040,
    State.READY_TO_SWITCH_ON: 0x0031,
    State.SWITCHED_ON: 0x0033,
    State.OPERATION_ENABLED: 0x0037,
    State.QUICK_STOP_ACTIVE: 0x0017,
    State.FAULT_REACTION_ACTIVE: 0x001F,
    State.FAULT: 0x0008,
}
# Other statusword bits
SW_WARNING: Final = 1 << 7
SW_REMOTE: Final = 1 << 9
SW_TARGET_REACHED: Final = 1 << 10
SW_INTERNAL_LIMIT: Final = 1 << 11
SW_FOLLOWS_COMMAND: Final = 1 << 12  # cyclic synchronous modes: the drive follows the target
SW_FOLLOWING_ERROR: Final = 1 << 13


def state_of(statusword: int) -> State:
    """The state a statusword reports; one matching no pattern is a drive in fault (a state
    nobody knows is no state to drive)."""
    for mask, value, state in STATUS_PATTERNS:
        if statusword & mask == value:
            return state
    return State.FAULT


class Command(IntEnum):
    """Controlword commands (bits 0–3 and 7), as a master sends them."""

    DISABLE_VOLTAGE = 0x0000
    QUICK_STOP = 0x0002
    SHUTDOWN = 0x0006
    SWITCH_ON = 0x0007  # also "disable operation" from operation enabled
    ENABLE_OPERATION = 0x000F
    FAULT_RESET = 0x0080  # acts on the 0 → 1 edge of bit 7


CW_FAULT_RESET: Final = 1 << 7
CW_HALT: Final = 1 << 8


def command_of(controlword: int) -> Command:
    """The command a controlword gives (the drive's side), fault reset aside (an edge of bit 7
    the drive tracks itself): CiA 402's table of bits 0–3."""
    if not controlword & 0x02:
        return Command.DISABLE_VOLTAGE  # xx0x
    if not controlword & 0x04:
        return Command.QUICK_STOP  # x01x
    if not controlword & 0x01:
        return Command.SHUTDOWN  # x110
    if controlword & 0x08:
        return Command.ENABLE_OPERATION  # 1111
    return Command.SWITCH_ON  # 0111


# The transitions a command makes (the drive's side); a pair not listed leaves the state.
TRANSITIONS: Final = {
    (State.SWITCH_ON_DISABLED, Command.SHUTDOWN): State.READY_TO_SWITCH_ON,
    (State.READY_TO_SWITCH_ON, Command.SWITCH_ON): State.SWITCHED_ON,
    # "switch on + enable operation" from ready goes one step a SYNC: switched on first
    (State.READY_TO_SWITCH_ON, Command.ENABLE_OPERATION): State.SWITCHED_ON,
    (State.SWITCHED_ON, Command.ENABLE_OPERATION): State.OPERATION_ENABLED,
    (State.SWITCHED_ON, Command.SHUTDOWN): State.READY_TO_SWITCH_ON,
    (State.OPERATION_ENABLED, Command.SWITCH_ON): State.SWITCHED_ON,
    (State.OPERATION_ENABLED, Command.SHUTDOWN): State.READY_TO_SWITCH_ON,
    (State.OPERATION_ENABLED, Command.QUICK_STOP): State.QUICK_STOP_ACTIVE,
    (State.QUICK_STOP_ACTIVE, Command.ENABLE_OPERATION): State.OPERATION_ENABLED,
    (State.READY_TO_SWITCH_ON, Command.QUICK_STOP): State.SWITCH_ON_DISABLED,
    (State.SWITCHED_ON, Command.QUICK_STOP): State.SWITCH_ON_DISABLED,
    (State.READY_TO_SWITCH_ON, Command.DISABLE_VOLTAGE): State.SWITCH_ON_DISABLED,
    (State.SWITCHED_ON, Command.DISABLE_VOLTAGE): State.SWITCH_ON_DISABLED,
    (State.OPERATION_ENABLED, Command.DISABLE_VOLTAGE): State.SWITCH_ON_DISABLED,
    (State.QUICK_STOP_ACTIVE, Command.DISABLE_VOLTAGE): State.SWITCH_ON_DISABLED,
}


def step(state: State, command: Command) -> State:
    """The state after a command (the drive's side: a fault reset is handled apart)."""
    return TRANSITIONS.get((state, command), state)


# The command a master sends to move the drive one step toward operation enabled.
TOWARD_ENABLED: Final = {
    State.NOT_READY_TO_SWITCH_ON: Command.DISABLE_VOLTAGE,  # it gets there by itself
    State.SWITCH_ON_DISABLED: Command.SHUTDOWN,
    State.READY_TO_SWITCH_ON: Command.SWITCH_ON,
    State.SWITCHED_ON: Command.ENABLE_OPERATION,
    State.OPERATION_ENABLED: Command.ENABLE_OPERATION,
    State.QUICK_STOP_ACTIVE: Command.DISABLE_VOLTAGE,  # a stop asked for is not undone
    State.FAULT_REACTION_ACTIVE: Command.DISABLE_VOLTAGE,
    State.FAULT: Command.DISABLE_VOLTAGE,  # bit 7 low: the edge a reset needs starts here
}


# -- process data --------------------------------------------------------------------------------
@dataclass(frozen=True)
class PdoObject:
    """An object rtctl maps into a PDO, by its name in the config."""

    name: str
    index: int
    subindex: int
    bits: int
    signed: bool

    @property
    def entry(self) -> int:
        """Its mapping entry: index << 16 | subindex << 8 | bits."""
        return (self.index << 16) | (self.subindex << 8) | self.bits

    @property
    def code(self) -> str:
        return f"0x{self.index:04X}" + (f":{self.subindex}" if self.subindex else "")


OBJECTS: Final = {
    o.name: o
    for o in (
        PdoObject("controlword", 0x6040, 0, 16, False),
        PdoObject("target_torque", 0x6071, 0, 16, True),
        PdoObject("statusword", 0x6041, 0, 16, False),
        PdoObject("position", 0x6064, 0, 32, True),
        PdoObject("torque", 0x6077, 0, 16, True),
        PdoObject("velocity", 0x606C, 0, 32, True),
        PdoObject("error_code", 0x603F, 0, 16, False),
        PdoObject("mode_display", 0x6061, 0, 8, True),
    )
}
BY_ENTRY: Final = {o.entry: o for o in OBJECTS.values()}

_FORMATS: Final = {(8, False): "B", (8, True): "b", (16, False): "H", (16, True): "h"}
_FORMATS_32: Final = {(32, False): "I", (32, True): "i"}


class PdoCodec:
    """One PDO's layout, from the mapping read back from the drive: its entries in order,
    packed little-endian as CANopen packs them. Built once; packing and unpacking are one
    struct call."""

    def __init__(self, cob_id: int, entries: tuple[int, ...]) -> None:
        self.cob_id = cob_id
        self.entries = entries
        objects = []
        for entry in entries:
            known = BY_ENTRY.get(entry)
            if known is None:
                raise ProtocolError(
                    f"PDO 0x{cob_id:03X}: mapping entry 0x{entry:08X} is none of rtctl's"
                )
            objects.append(known)
        self.objects = tuple(objects)
        self.names = tuple(o.name for o in objects)
        formats = {**_FORMATS, **_FORMATS_32}
        self._struct = struct.Struct("<" + "".join(formats[(o.bits, o.signed)] for o in objects))
        self.length = self._struct.size
        if self.length > 8:
            raise ProtocolError(f"PDO 0x{cob_id:03X}: {8 * self.length} bits, more than 64")

    def index(self, name: str) -> int:
        """Where `name` sits among the unpacked values, or -1."""
        return self.names.index(name) if name in self.names else -1

    def unpack(self, data: bytes | bytearray) -> tuple[int, ...] | None:
        """The values, or None for a frame of the wrong length."""
        if len(data) != self.length:
            return None
        values: tuple[int, ...] = self._struct.unpack(data)
        return values

    def pack(self, *values: int) -> bytes:
        return self._struct.pack(*values)


# -- errors in words ------------------------------------------------------------------------------
ERROR_CODES: Final = {
    0x0000: "error reset or no error",
    0x1000: "generic error",
    0x2310: "continuous over current",
    0x2320: "short circuit at outputs",
    0x3210: "DC link over voltage",
    0x3220: "DC link under voltage",
    0x4210: "excess temperature device",
    0x5530: "non-volatile memory error",
    0x6100: "internal software error",
    0x7305: "incremental sensor 1 fault",
    0x8110: "CAN overrun",
    0x8120: "CAN in error passive mode",
    0x8130: "life guard error or heartbeat error",
    0x8140: "recovered from bus off",
    0x8611: "following error",
    0xFF00: "manufacturer specific",
}
HEARTBEAT_ERROR: Final = 0x8130
FOLLOWING_ERROR: Final = 0x8611
OVER_CURRENT: Final = 0x2310


def describe_error(code: int) -> str:
    name = ERROR_CODES.get(code) or ERROR_CODES.get(code & 0xFF00)
    return f"0x{code:04X} ({name})" if name else f"0x{code:04X}"


@dataclass(frozen=True)
class Emergency:
    code: int
    register: int
    manufacturer: bytes

    def text(self) -> str:
        extra = self.manufacturer.hex(" ") if any(self.manufacturer) else "none"
        return (
            f"EMCY {describe_error(self.code)}, error register 0x{self.register:02X}, "
            f"manufacturer bytes {extra}"
        )


def emergency(data: bytes | bytearray) -> Emergency | None:
    """An EMCY frame's content, or None for one of the wrong length."""
    if len(data) != 8:
        return None
    code, register = struct.unpack_from("<HB", data)
    return Emergency(code, register, bytes(data[3:8]))


def emergency_frame(code: int, register: int, manufacturer: bytes = b"\0" * 5) -> bytes:
    return struct.pack("<HB", code, register) + manufacturer[:5].ljust(5, b"\0")


SDO_ABORTS: Final = {
    0x05030000: "toggle bit not alternated",
    0x05040000: "SDO protocol timed out",
    0x05040001: "command specifier not valid or unknown",
    0x06010000: "unsupported access to an object",
    0x06010001: "attempt to read a write only object",
    0x06010002: "attempt to write a read only object",
    0x06020000: "object does not exist in the object dictionary",
    0x06040041: "object cannot be mapped to the PDO",
    0x06040042: "the number and length of the objects to be mapped would exceed the PDO length",
    0x06040043: "general parameter incompatibility",
    0x06040047: "general internal incompatibility in the device",
    0x06060000: "access failed due to a hardware error",
    0x06070010: "data type does not match, length of service parameter does not match",
    0x06090011: "sub-index does not exist",
    0x06090030: "invalid value for parameter (download only)",
    0x06090031: "value of parameter written too high (download only)",
    0x06090032: "value of parameter written too low (download only)",
    0x060A0023: "resource not available: SDO connection",
    0x08000000: "general error",
    0x08000020: "data cannot be transferred or stored to the application",
    0x08000021: "data cannot be transferred because of local control",
    0x08000022: "data cannot be transferred because of the present device state",
}


def describe_abort(code: int) -> str:
    return f"0x{code:08X} ({SDO_ABORTS.get(code, 'an abort code CiA 301 does not list')})"


def interpolation_period(seconds: float) -> tuple[int, int]:
    """0x60C2's (value, index) for a period: value · 10^index s, value in 1..255, the index
    as large as keeps it exact to the microsecond."""
    for index in (-3, -4, -5, -6):
        value = seconds / 10.0**index
        if abs(value - round(value)) < 1e-6 and 1 <= round(value) <= 255:
            return round(value), index
    raise ProtocolError(f"no interpolation period of whole units for {seconds:g} s")
