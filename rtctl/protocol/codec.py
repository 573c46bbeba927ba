"""The rig protocol: config/testbed.dbc compiled once into pure encode/decode functions.

cantools reads the DBC (the contract lives in data); the hot path does not call cantools per
frame, because its encode/decode costs tens of microseconds. Instead each message's signal
layout (start bit, length, sign, scale, offset) is taken from cantools once and packed with
integer shifts. Tests check these codecs against cantools itself. The driver and the simulated
rig device both import this module, so the two ends of the bus cannot drift apart.

Frames that carry a `Checksum` signal protect bytes 0..6 and the frame id with CRC-8/SAE-J1850;
`Counter` signals roll over at 256.
"""

from __future__ import annotations

import functools
import hashlib
import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Final

from rtctl.config.shipped import config_dir
from rtctl.errors import ProtocolError
from rtctl.protocol.crc import chunk_tables, register, register_after_zeros

if TYPE_CHECKING:
    import can


def default_dbc_path() -> Path:
    return config_dir() / "testbed.dbc"


@dataclass(frozen=True)
class SignalLayout:
    name: str
    start: int
    length: int
    signed: bool
    scale: float
    offset: float
    integer: bool  # scale 1 and offset 0: decoded as int, not float

    @property
    def raw_min(self) -> int:
        return -(1 << (self.length - 1)) if self.signed else 0

    @property
    def raw_max(self) -> int:
        return (1 << (self.length - 1)) - 1 if self.signed else (1 << self.length) - 1


class FrameLayout:
    """One DBC message as a pure codec. `pack` saturates values to each signal's raw range."""

    def __init__(
        self,
        name: str,
        frame_id: int,
        length: int,
        signals: list[SignalLayout],
        cycle_time_s: float | None = None,
    ):
        self.name = name
        self.cycle_time_s = cycle_time_s  # the DBC's GenMsgCycleTime, for periodic frames
        self.frame_id = frame_id
        self.length = length
        self.signals = tuple(s for s in signals if s.name != "Checksum")
        self.names = tuple(s.name for s in self.signals)
        checksum = [s for s in signals if s.name == "Checksum"]
        self.has_checksum = bool(checksum)
        if checksum:
            c = checksum[0]
            if c.length != 8 or c.start != 8 * (length - 1) or c.signed:
                raise ProtocolError(f"{name}: Checksum must be the unsigned last byte")
        # CRC of the frame id, computed once: the per-frame CRC continues from it.
        self._id_crc = register(0xFF, bytes((frame_id & 0xFF, (frame_id >> 8) & 0xFF)))
        self.pack: Callable[..., bytes]
        self.unpack: Callable[[bytes | bytearray], tuple[Any, ...] | None]
        self.pack, self.unpack = self._compile()

    def index(self, name: str) -> int:
        return self.names.index(name)

    def signal(self, name: str) -> SignalLayout:
        return self.signals[self.index(name)]

    @property
    def fingerprint(self) -> str:
        """Everything the codec is built from: two layouts with one fingerprint share a codec
        (rtctl/protocol/testbed_codecs.py is looked up by it)."""
        layout = repr((self.name, self.frame_id, self.length, self.has_checksum, self.signals))
        return hashlib.sha256(layout.encode()).hexdigest()[:16]

    def _crc_expression(self) -> str:
        """The frame's CRC from `word` (its bytes but the checksum's, as a little-endian
        integer) as one expression of lookups in the tables `crc_tables` names."""
        nbytes = self.length - 1
        constant = register_after_zeros(self._id_crc, nbytes) ^ 0xFF
        terms = [str(constant)]
        for j, name in enumerate(self.crc_tables()):
            mask = 0xFFFF if 2 * j + 1 < nbytes else 0xFF
            shift = f"(word >> {16 * j})" if j else "word"
            terms.append(f"{name}[{shift} & {mask}]")
        return " ^ ".join(terms)

    def source(self) -> str:
        """`pack_<name>(v0, v1, ...)` and `unpack_<name>(data)` as straight-line, typed
        Python with this frame's shifts, masks and scales as constants, as moteus builds its
        codecs once at import: the generic loop over signals costs twice as much, three frames
        a cycle. `pack` saturates each value to its signal's raw range; integer signals (scale
        1, offset 0: counters, states, flags) take an int or a bool as it is. `unpack` returns
        None when the length or the checksum is wrong. The types let mypyc compile the
        generated module (rtctl/protocol/testbed_codecs.py) to C."""
        kinds = ["int" if s.integer else "float" for s in self.signals]
        params = ", ".join(f"v{i}: {kind}" for i, kind in enumerate(kinds))
        result = f"tuple[{', '.join(kinds)}] | None"
        pack = [f"def pack_{self.name}({params}) -> bytes:", "    word = 0"]
        unpack = [
            f"def unpack_{self.name}(data: bytes | bytearray) -> {result}:",
            f"    if len(data) != {self.length}:",
            "        return None",
            "    word = int.from_bytes(data, 'little')",
        ]
        if self.has_checksum:
            # The checksum byte is split off first: the rest of an 8-byte frame, 56 bits, is
            # a small int to the interpreter and a machine word to mypyc, where all 64 bits
            # would take the arbitrary-precision path for every shift and mask.
            crc = self._crc_expression()
            top = 8 * (self.length - 1)
            unpack += [
                f"    checksum = word >> {top}",
                f"    word &= {(1 << top) - 1}",
                f"    if checksum != {crc}:",
                "        return None",
            ]
        outs = []
        for i, sig in enumerate(self.signals):
            mask = (1 << sig.length) - 1
            # As cantools encodes: (value - offset) / scale, rounded; a zero offset is left out
            # (x - 0.0 is x, and x + 0.0 differs from x only in the sign of a zero).
            shifted = f"(v{i} - {sig.offset!r})" if sig.offset else f"v{i}"
            if sig.integer:
                pack.append(f"    r{i} = v{i}")  # counters, states, flags: int or bool
            else:
                pack.append(f"    r{i} = round({shifted} / {sig.scale!r})")
            pack += [
                f"    r{i} = {sig.raw_min} if r{i} < {sig.raw_min} else "
                f"({sig.raw_max} if r{i} > {sig.raw_max} else r{i})",
                f"    word |= (r{i} & {mask}) << {sig.start}",
            ]
            unpack.append(f"    r{i} = (word >> {sig.start}) & {mask}")
            if sig.signed:
                unpack.append(f"    if r{i} >= {1 << (sig.length - 1)}:")
                unpack.append(f"        r{i} -= {1 << sig.length}")
            if sig.integer:
                outs.append(f"r{i}")
            else:
                outs.append(f"r{i} * {sig.scale!r}" + (f" + {sig.offset!r}" if sig.offset else ""))
        if self.has_checksum:
            pack.append(f"    word |= ({crc}) << {top}")  # the one step beyond 56 bits
        pack.append(f"    return word.to_bytes({self.length}, 'little')")
        unpack.append(f"    return ({', '.join(outs)},)")
        return "\n".join(pack) + "\n\n\n" + "\n".join(unpack) + "\n"

    def crc_tables(self) -> dict[str, tuple[int, int]]:
        """The tables `source()` reads, in order: name -> (n, j), table j of
        rtctl.protocol.crc.chunk_tables(n)."""
        if not self.has_checksum:
            return {}
        n = self.length - 1
        return {f"CRC{n}_{j}": (n, j) for j in range(len(chunk_tables(n)))}

    def _compile(
        self,
    ) -> tuple[Callable[..., bytes], Callable[[bytes | bytearray], tuple[Any, ...] | None]]:
        """This frame's codec: the generated module's when it was generated from this very
        layout (compiled with mypyc if it was built), else `source()` compiled here."""
        from rtctl.protocol import testbed_codecs

        if testbed_codecs.FINGERPRINTS.get(self.name) == self.fingerprint:
            return (
                getattr(testbed_codecs, f"pack_{self.name}"),
                getattr(testbed_codecs, f"unpack_{self.name}"),
            )
        namespace: dict[str, Any] = {
            name: chunk_tables(n)[j] for name, (n, j) in self.crc_tables().items()
        }
        exec(
            compile(self.source(), f"<rtctl/protocol/codec.py codec {self.name}>", "exec"),
            namespace,
        )
        return namespace[f"pack_{self.name}"], namespace[f"unpack_{self.name}"]


def set_payload(frame: can.Message, payload: bytes) -> None:
    """Give a frame an immutable payload: a frame is refilled by swapping its payload, never
    by writing into it. python-can's virtual bus (real-time simulation) deep-copies each frame
    it delivers; deepcopy takes bytes by reference but copies a bytearray through the generic
    reduce machinery (about 4 µs a frame). python-can's interfaces read `data` as any
    bytes-like, though it is annotated as bytearray."""
    frame.data = payload  # type: ignore[assignment]
    # The length goes with it: an interface that serialises frames (udp_multicast) refuses a
    # frame whose dlc is not its data's length.
    frame.dlc = len(payload)


def payload(frame: can.Message) -> bytes | bytearray:
    """A frame's payload as it is: bytes (set_payload, python-can's virtual bus) or a
    bytearray (python-can's own frames). Read through this, not `frame.data`, in code that is
    compiled (tools/build_native.py): mypyc checks an attribute against its annotation, and
    python-can annotates `data` as bytearray only."""
    anything: Any = frame
    data: bytes | bytearray = anything.data
    return data


REQUIRED = {
    "Sync": ("Counter",),
    "EncoderFeedback": ("Counter", "Position", "Velocity"),
    "AmplifierStatus": (
        "Counter",
        "State",
        "FaultCode",
        "Applied",
        "Saturated",
        "WatchdogTripped",
        "SampleTime",
    ),
    "AmplifierCommand": ("Counter", "Enable", "FaultReset", "Command"),
    "ControllerHeartbeat": ("State", "Counter"),
    "ServoHeartbeat": ("State", "Counter", "Protocol"),
}

# Amplifier states as the DBC's VAL_ table names them.
# (Final: compiled, they are literals in the code that uses them.)
AMP_DISABLED: Final = 0
AMP_ENABLED: Final = 1
AMP_FAULT: Final = 2
# Amplifier fault codes (AmplifierStatus.FaultCode).
FAULT_NONE: Final = 0
FAULT_COMMAND_TIMEOUT: Final = 1
FAULT_OVERCURRENT: Final = 2
FAULT_NAMES = {
    FAULT_NONE: "none",
    FAULT_COMMAND_TIMEOUT: "command timeout",
    FAULT_OVERCURRENT: "overcurrent",
}
# Heartbeat states.
NODE_OPERATIONAL: Final = 1
NODE_STOPPED: Final = 2


class TestbedProtocol:
    """All frames of the test-bed, by role, and the constants both ends derive from the DBC.
    Signals are in the order REQUIRED lists them."""

    def __init__(self, frames: dict[str, FrameLayout], version: int = 0):
        self.frames = frames
        # The protocol version (the DBC's VERSION "rtctl-testbed-N"), which the servo
        # announces in every heartbeat.
        self.version = version
        self.sync = frames["Sync"]
        self.feedback = frames["EncoderFeedback"]
        self.status = frames["AmplifierStatus"]
        self.command = frames["AmplifierCommand"]
        self.controller_heartbeat = frames["ControllerHeartbeat"]
        self.servo_heartbeat = frames["ServoHeartbeat"]
        # The encoder position is sent modulo this many counts (its signal's width).
        self.position_wrap = 1 << self.feedback.signal("Position").length
        # Frames sent once per control cycle, in the order a cycle sends them.
        self.cycle_frames = (self.sync, self.feedback, self.status, self.command)
        self.heartbeats = (self.controller_heartbeat, self.servo_heartbeat)
        self.lengths = {f.frame_id: f.length for f in frames.values()}
        sample_time = self.status.signal("SampleTime")
        self.sample_time_wrap_us = 1 << sample_time.length

    @property
    def heartbeat_period_s(self) -> float:
        period = self.servo_heartbeat.cycle_time_s
        assert period is not None  # load_protocol refuses a DBC without it
        return period

    def unwrap(self, raw_counts: int, last_raw: int) -> int:
        """The signed count change from `last_raw` to `raw_counts` across the wrap."""
        half = self.position_wrap >> 1
        return (raw_counts - last_raw + half) % self.position_wrap - half

    def sample_interval_s(self, stamp_us: int, last_stamp_us: int) -> float:
        """Seconds between two of the drive's SampleTime stamps, across the wrap (intervals
        shorter than the wrap, 4.19 s, are exact; the watchdogs stop a run long before)."""
        return ((stamp_us - last_stamp_us) % self.sample_time_wrap_us) * 1e-6

    def sample_stamp(self, t: float) -> int:
        """A drive's clock reading `t` (s) as the SampleTime signal carries it."""
        return round(t * 1e6) % self.sample_time_wrap_us

    def wrap(self, counts: int) -> int:
        """A count as the Position signal carries it (signed, modulo the wrap)."""
        half = self.position_wrap >> 1
        return (counts + half) % self.position_wrap - half


def _layout_from_cantools(msg: Any) -> FrameLayout:
    signals = []
    for s in msg.signals:
        if s.byte_order != "little_endian":
            raise ProtocolError(f"{msg.name}.{s.name}: only little-endian signals are supported")
        scale, offset = float(s.scale), float(s.offset)
        signals.append(
            SignalLayout(
                s.name,
                s.start,
                s.length,
                s.is_signed,
                scale,
                offset,
                scale == 1.0 and offset == 0.0,
            )
        )
    cycle_time = msg.cycle_time / 1000.0 if msg.cycle_time else None
    return FrameLayout(msg.name, msg.frame_id, msg.length, signals, cycle_time)


@functools.lru_cache(maxsize=8)
def load_protocol(path: str | None = None) -> TestbedProtocol:
    """Load and check the DBC (the packaged one by default); raise ProtocolError if it lacks
    a message or signal the protocol needs, or orders the signals differently."""
    import cantools  # late: only loading needs it

    dbc = Path(path) if path else default_dbc_path()
    try:
        db = cantools.database.load_file(str(dbc))
    except Exception as exc:  # cantools raises a different error per parse failure
        raise ProtocolError(f"cannot load {dbc}: {exc}") from None
    if not isinstance(db, cantools.database.can.Database):
        raise ProtocolError(f"{dbc} is not a CAN database")
    frames = {}
    for name, wanted in REQUIRED.items():
        try:
            msg = db.get_message_by_name(name)
        except KeyError:
            raise ProtocolError(f"{dbc}: no message {name}") from None
        layout = _layout_from_cantools(msg)
        if layout.names != wanted:
            raise ProtocolError(f"{dbc}: {name} signals are {layout.names}, expected {wanted}")
        frames[name] = layout
    for name in ("ControllerHeartbeat", "ServoHeartbeat"):
        if frames[name].cycle_time_s is None:
            raise ProtocolError(f"{dbc}: {name} has no GenMsgCycleTime (its period)")
    match = re.fullmatch(r"rtctl-testbed-(\d+)", db.version or "")
    if match is None:
        raise ProtocolError(f'{dbc}: VERSION is {db.version!r}, expected "rtctl-testbed-N"')
    return TestbedProtocol(frames, int(match.group(1)))
