"""What the cycle needs of a CiA 402 drive, set by SDO during bring-up: its period (the
interpolation period 0x60C2 within the ranges the dictionary allows, the communication cycle
period 0x1006 where it has one, the SYNC COB-ID) and its PDOs (each switched off, mapped, made
synchronous, switched on, read back and compared; the unused ones switched off)."""

from __future__ import annotations

from drivers.cia402_sdo import SdoAccess
from rtctl.config.cia402_settings import PdoName
from rtctl.config.hardware import DriverSettings
from rtctl.errors import HardwareError
from rtctl.protocol import cia402 as co


class CycleSetup(SdoAccess):
    settings: DriverSettings
    tpdo_layout: tuple[tuple[PdoName, ...], ...]  # the TPDOs less what the dictionary lacks

    def configure_periods(self) -> None:
        period = self.settings.period_s
        if self._has(0x60C2, 1) and self._has(0x60C2, 2):
            self._configure_interpolation(period)
        else:
            self.result.notes.append("no 0x60C2: the drive takes its cycle from the SYNCs")
        if self._has(0x1006) and self._writable(0x1006):
            self.write(0x1006, 0, round(period * 1e6), "communication cycle period (µs)")
        else:
            self.note("no 0x1006 (communication cycle period): not set, the SYNCs pace the drive")
        if self._has(0x1005):
            sync = int(self.read(0x1005, 0, "SYNC COB-ID"))
            if sync & 0x7FF != co.SYNC_ID:
                if not self._writable(0x1005):
                    raise HardwareError(
                        f"the drive's SYNC COB-ID 0x1005 = 0x{sync:08X} is read-only and not 0x080"
                    )
                self.write(0x1005, 0, co.SYNC_ID, "SYNC COB-ID")
            elif not self._writable(0x1005):
                self.note("0x1005 (SYNC COB-ID) is read-only: it is 0x080 already")

    def _configure_interpolation(self, period: float) -> None:
        """0x60C2 = the period; an index the drive fixes (read-only) is read and kept to."""
        if self._writable(0x60C2, 2):
            value, index = self._interpolation(period)
            self.write(0x60C2, 1, value, "interpolation time period value")
            self.write(0x60C2, 2, index, "interpolation time index")
            return
        index = int(self.read(0x60C2, 2, "interpolation time index (read-only)"))
        units = period / 10.0**index
        if abs(units - round(units)) > 1e-6 or not 1 <= round(units) <= 255:
            raise HardwareError(
                f"the drive fixes 0x60C2's index at {index} (read-only): {period * 1e3:g} ms is "
                "no whole number of its units; run at a rate it allows"
            )
        self.note(f"0x60C2:2 (interpolation time index) is read-only: kept at {index}")
        self.write(0x60C2, 1, round(units), "interpolation time period value")

    def _interpolation(self, period: float) -> tuple[int, int]:
        """0x60C2's (value, index) for the period, within what the dictionary allows."""
        value_var, index_var = self.od[0x60C2][1], self.od[0x60C2][2]
        tried = []
        for index in (-3, -4, -5, -6):
            value = period / 10.0**index
            if abs(value - round(value)) > 1e-6 or not 1 <= round(value) <= 255:
                continue
            tried.append((round(value), index))
            fits_value = (value_var.min is None or round(value) >= value_var.min) and (
                value_var.max is None or round(value) <= value_var.max
            )
            fits_index = (index_var.min is None or index >= index_var.min) and (
                index_var.max is None or index <= index_var.max
            )
            if fits_value and fits_index:
                return round(value), index
        lows = f"{value_var.min}..{value_var.max} × 10^{index_var.min}..{index_var.max} s"
        raise HardwareError(
            f"the drive's 0x60C2 allows {lows}: no interpolation period of {period * 1e3:g} ms "
            f"(tried {tried}); run at a rate it allows"
        )

    def map_pdos(self) -> None:
        nid = self.result.node_id
        rpdo = tuple(co.OBJECTS[n].entry for n in self.cfg.rpdo)
        self.result.rpdo = self._map(0x1400, co.RPDO_BASE[0] + nid, rpdo, "RPDO1")
        tpdos = []
        for k, names in enumerate(self.tpdo_layout):
            entries = tuple(co.OBJECTS[n].entry for n in names)
            tpdos.append(self._map(0x1800 + k, co.TPDO_BASE[k] + nid, entries, f"TPDO{k + 1}"))
        self.result.tpdos = tuple(tpdos)
        pdos = [("RPDO1", self.result.rpdo)] + [(f"TPDO{k}", c) for k, c in enumerate(tpdos, 1)]
        self.result.found["mapping"] = (
            "; ".join(f"{name} 0x{c.cob_id:03X} {', '.join(c.names)}" for name, c in pdos)
            + ": read back as written, TPDOs on every SYNC"
        )
        for k in range(len(self.tpdo_layout), 4):
            self._switch_off(0x1800 + k, f"TPDO{k + 1}")
        for k in range(1, 4):
            self._switch_off(0x1400 + k, f"RPDO{k + 1}")

    def _map(
        self, communication: int, cob_id: int, entries: tuple[int, ...], name: str
    ) -> co.PdoCodec:
        mapping = communication + 0x200
        for index in (communication, mapping):
            if index not in self.od:
                raise HardwareError(f"the drive's dictionary has no 0x{index:04X} ({name})")
        current = int(self.read(communication, 1, f"{name} COB-ID"))
        extra = current & co.COB_NO_RTR if communication >= 0x1800 else 0
        rtr = co.COB_NO_RTR
        self.write(communication, 1, co.COB_INVALID | extra | cob_id, f"{name} COB-ID, off", rtr)
        self.write(mapping, 0, 0, f"{name} mapping count, 0")
        for k, entry in enumerate(entries, start=1):
            self.write(mapping, k, entry, f"{name} mapping entry {k}")
        self.write(mapping, 0, len(entries), f"{name} mapping count")
        self.write(communication, 2, co.SYNCHRONOUS, f"{name} transmission type (every SYNC)")
        self.write(communication, 1, extra | cob_id, f"{name} COB-ID, on", rtr)
        back = tuple(
            int(self.read(mapping, k, f"{name} entry {k}")) for k in range(1, len(entries) + 1)
        )
        count = int(self.read(mapping, 0, f"{name} count"))
        kind = int(self.read(communication, 2, f"{name} transmission type"))
        cob = int(self.read(communication, 1, f"{name} COB-ID")) & ~co.COB_NO_RTR
        if (back, count, kind, cob) != (entries, len(entries), co.SYNCHRONOUS, cob_id):
            raise HardwareError(
                f"{name} read back differs from what was written: entries "
                f"{[hex(e) for e in back]} (wrote {[hex(e) for e in entries]}), count {count}, "
                f"transmission type {kind}, COB-ID 0x{cob:X}"
            )
        codec = co.PdoCodec(cob_id, back)
        self.event(
            f"{name} 0x{cob_id:03X}: {', '.join(codec.names)} ({8 * codec.length} bits), every SYNC"
        )
        return codec

    def _switch_off(self, communication: int, name: str) -> None:
        if not self._has(communication, 1):
            return
        current = int(self.read(communication, 1, f"{name} COB-ID"))
        if current & co.COB_INVALID:
            return
        try:
            off = current | co.COB_INVALID
            self.write(communication, 1, off, f"{name} COB-ID, off (unused)", co.COB_NO_RTR)
        except HardwareError:
            self.note(f"{name} could not be switched off (0x{communication:04X}:1 refused)")
