"""A CiA 402 drive's states as the HAL's, and the faults its driver reports, as codes and in
words: the drive's own 16-bit error codes (0x603F, an EMCY's), and two of the driver's above
them: an EMCY (its code added to EMCY_FAULT: the drive said so before its statusword could) and
a heartbeat that left operational (the NMT state added to LEFT_OPERATIONAL: a boot-up is the
drive resetting itself)."""

from __future__ import annotations

from typing import Final

from rtctl.core.hal import DriveState
from rtctl.protocol import cia402 as co

# The CiA 402 states as the HAL's (ready to switch on and switched on are on their way).
DRIVE_STATES: Final = {
    co.State.NOT_READY_TO_SWITCH_ON: DriveState.DISABLED,
    co.State.SWITCH_ON_DISABLED: DriveState.DISABLED,
    co.State.READY_TO_SWITCH_ON: DriveState.ENABLING,
    co.State.SWITCHED_ON: DriveState.ENABLING,
    co.State.OPERATION_ENABLED: DriveState.ENABLED,
    co.State.QUICK_STOP_ACTIVE: DriveState.DISABLED,
    co.State.FAULT_REACTION_ACTIVE: DriveState.FAULT,
    co.State.FAULT: DriveState.FAULT,
}

LEFT_OPERATIONAL: Final = 0x10000  # + the NMT state the drive's heartbeat reports
EMCY_FAULT: Final = 0x20000  # + the EMCY's error code
# The drive's watchdog on the controller: its heartbeat consumer timing out (0x8130), seen in
# the error code or as the EMCY that announced it.
WATCHDOG_FAULTS: Final = (co.HEARTBEAT_ERROR, EMCY_FAULT + co.HEARTBEAT_ERROR)


def describe_fault(code: int) -> str:
    if code >= EMCY_FAULT:
        return f"EMCY {co.describe_error(code - EMCY_FAULT)}"
    if code >= LEFT_OPERATIONAL:
        state = code - LEFT_OPERATIONAL
        if state == co.BOOTUP:
            return "the drive reset itself (boot-up mid-run)"
        name = co.NMT_STATE_NAMES.get(state, f"0x{state:02X}")
        return f"the drive left operational (NMT state {name})"
    return f"error code {co.describe_error(code)}"
