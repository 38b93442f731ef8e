"""Encoding and decoding CAN frames by the DBC, fast enough for a 100 Hz lockstep loop.

The database is loaded with cantools, and cantools' ``Message`` objects are the truth about
every frame's layout. For each message whose signals are little-endian integers on byte
boundaries (all of ``dbc/rbs.dbc``), `FrameCodec` compiles that layout into one
``struct.Struct`` call: about ten times faster than ``Message.encode``/``decode`` and
bit-identical to them (the tests check every message against cantools). Any other layout
falls back to cantools itself. Encoding saturates each value to its signal's range, as an ECU
does, so a bad value never wraps around or raises. Where the kernel's compiled helper is
built (`cosim.compiled`), the same layout runs in C, bit for bit as the Python functions
(which stay as ``py_encode``, ``py_decode`` and ``py_decode_into``, and are tested against
it); its ``native`` codec is what the runtime's compiled loops take.
"""

from __future__ import annotations

import hashlib
import struct
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import cantools

from cosim.compiled import KERNEL
from cosim.errors import ConfigError

_FORMATS = {
    (8, False): "B",
    (8, True): "b",
    (16, False): "H",
    (16, True): "h",
    (32, False): "I",
    (32, True): "i",
}


@dataclass(frozen=True)
class SignalSpec:
    """What the codec needs of one signal."""

    name: str
    scale: float
    offset: float
    lo: float  # physical range after saturation
    hi: float
    raw_lo: int
    raw_hi: int
    integer: bool  # scale 1, offset 0: decoded as int, like cantools


def _spec(sig) -> SignalSpec:
    bits, signed = sig.length, sig.is_signed
    raw_lo, raw_hi = (-(1 << (bits - 1)), (1 << (bits - 1)) - 1) if signed else (0, (1 << bits) - 1)
    lo = sig.minimum if sig.minimum is not None else raw_lo * sig.scale + sig.offset
    hi = sig.maximum if sig.maximum is not None else raw_hi * sig.scale + sig.offset
    lo, hi = min(lo, hi), max(lo, hi)
    integer = sig.scale == 1 and sig.offset == 0
    return SignalSpec(
        sig.name, float(sig.scale), float(sig.offset), lo, hi, raw_lo, raw_hi, integer
    )


def _struct_format(message) -> str | None:
    """The struct format of a message, or None if its layout is not byte-aligned integers."""
    if message.is_multiplexed() or message.length > 64:
        return None
    pos, fmt = 0, "<"
    for sig in sorted(message.signals, key=lambda s: s.start):
        key = (sig.length, sig.is_signed)
        if (
            sig.byte_order != "little_endian"
            or sig.is_float
            or key not in _FORMATS
            or sig.start % 8
            or sig.start < pos
        ):
            return None
        fmt += "x" * ((sig.start - pos) // 8) + _FORMATS[key]
        pos = sig.start + sig.length
    return fmt + "x" * ((message.length * 8 - pos) // 8)


class FrameCodec:
    """Encoder and decoder of one DBC message."""

    def __init__(self, message):
        self.message = message
        self.name: str = message.name
        self.frame_id: int = message.frame_id
        self.is_extended: bool = message.is_extended_frame
        self.length: int = message.length
        self.cycle_time: float | None = message.cycle_time / 1000 if message.cycle_time else None
        fmt = _struct_format(message)
        ordered = sorted(message.signals, key=lambda s: s.start) if fmt else message.signals
        self.signals: tuple[SignalSpec, ...] = tuple(_spec(s) for s in ordered)
        self.signal_names = tuple(s.name for s in self.signals)
        self._struct = struct.Struct(fmt) if fmt else None
        #: the compiled codec of this layout, or None (no helper, or another layout)
        self.native = None
        if self._struct is not None:  # straight-line code for this layout, as namedtuple does
            self.py_encode = self.encode = self._compile_encoder()  # type: ignore[method-assign]
            self.py_decode = self.decode = self._compile_decoder()  # type: ignore[method-assign]
            self.py_decode_into = self.decode_into = self._compile_decoder_into()  # type: ignore[method-assign]
            if KERNEL is not None:
                self.native = KERNEL.Codec(self.name, self.length, self._layout(), self.py_encode)
                self.encode = self.native.encode  # type: ignore[method-assign]
                self.decode = self.native.decode  # type: ignore[method-assign]
                self.decode_into = self.native.decode_into  # type: ignore[method-assign]
        counters = [s for s in message.signals if s.name.endswith("_Counter")]
        self.counter: str | None = counters[0].name if counters else None
        #: the byte that holds the counter when it is one whole byte (read without decoding)
        self.counter_byte: int | None = None
        if counters and counters[0].length == 8 and not counters[0].is_signed:
            c = counters[0]
            aligned = 0 if c.byte_order == "little_endian" else 7  # the start bit in its byte
            if c.start % 8 == aligned:
                self.counter_byte = c.start // 8

    def raw(self, values: Mapping[str, float]) -> list[int]:
        """Raw integers of every signal, saturated; a missing or NaN value encodes as 0."""
        out = []
        for s in self.signals:
            v = values.get(s.name, 0.0)
            if not s.lo <= v <= s.hi:
                v = s.lo if v < s.lo else (s.hi if v > s.hi else 0.0)  # NaN compares false
            r = round((v - s.offset) / s.scale)
            out.append(s.raw_lo if r < s.raw_lo else (s.raw_hi if r > s.raw_hi else r))
        return out

    def encode(self, values: Mapping[str, float]) -> bytes:
        """The frame's data bytes for physical signal values."""
        scaled = {
            s.name: r * s.scale + s.offset
            for s, r in zip(self.signals, self.raw(values), strict=True)
        }
        return bytes(self.message.encode(scaled, strict=False))

    def decode(self, data: bytes | bytearray) -> dict[str, float]:
        """Physical signal values of the frame's data; raises ValueError on a short frame."""
        if len(data) < self.length:
            raise ValueError(f"{self.name}: {len(data)} data bytes, the DBC says {self.length}")
        return dict(self.message.decode(bytes(data), decode_choices=False))

    def _clamps(self, s: SignalSpec) -> bool:
        """Whether a signal's raw value is clamped to its range after rounding (where its
        physical range could round past it)."""
        return (
            round((s.lo - s.offset) / s.scale) < s.raw_lo
            or round((s.hi - s.offset) / s.scale) > s.raw_hi
        )

    def _layout(self) -> tuple:
        """Every signal as the compiled codec takes it: name, bytes, signed, byte offset,
        scale, offset, range, raw range, decoded as an integer, clamped."""
        out = []
        ordered = sorted(self.message.signals, key=lambda x: x.start)
        for spec, sig in zip(self.signals, ordered, strict=True):
            out.append(
                (
                    spec.name,
                    sig.length // 8,
                    sig.is_signed,
                    sig.start // 8,
                    spec.scale,
                    spec.offset,
                    spec.lo,
                    spec.hi,
                    float(spec.raw_lo),
                    float(spec.raw_hi),
                    spec.integer,
                    self._clamps(spec),
                )
            )
        return tuple(out)

    def _compile_encoder(self):
        """`encode` for a struct layout: the steps of `raw` unrolled per signal, then pack."""
        lines = ["def encode(values):", "    get = values.get"]
        for i, s in enumerate(self.signals):
            lo, hi = repr(s.lo), repr(s.hi)
            lines += [
                f"    v = get({s.name!r}, 0.0)",
                f"    if not {lo} <= v <= {hi}:",
                f"        v = {lo} if v < {lo} else ({hi} if v > {hi} else 0.0)",
                f"    r{i} = round((v - {s.offset!r}) / {s.scale!r})",
            ]
            if self._clamps(s):
                lines.append(
                    f"    r{i} = {s.raw_lo} if r{i} < {s.raw_lo} else "
                    f"({s.raw_hi} if r{i} > {s.raw_hi} else r{i})"
                )
        lines.append(f"    return pack({', '.join(f'r{i}' for i in range(len(self.signals)))})")
        return _compile(lines, "encode", pack=self._struct.pack)

    def _compile_decoder(self):
        """`decode` for a struct layout: unpack, then scale each signal as cantools does."""
        raws = [f"r{i}" for i in range(len(self.signals))]
        items = []
        for r, s in zip(raws, self.signals, strict=True):
            expr = r if s.integer else f"{r} * {s.scale!r} + {s.offset!r}"
            items.append(f"{s.name!r}: {expr}")
        lines = [
            "def decode(data):",
            f"    if len(data) < {self.length}:",
            f"        raise ValueError(f'{self.name}: {{len(data)}} data bytes, the DBC says "
            f"{self.length}')",
            f"    {', '.join(raws)}, = unpack_from(data)",
            f"    return {{{', '.join(items)}}}",
        ]
        return _compile(lines, "decode", unpack_from=self._struct.unpack_from)

    def _compile_decoder_into(self):
        """`decode_into` for a struct layout: `decode`, written straight into a table."""
        raws = [f"r{i}" for i in range(len(self.signals))]
        lines = [
            "def decode_into(data, values):",
            f"    if len(data) < {self.length}:",
            f"        raise ValueError(f'{self.name}: {{len(data)}} data bytes, the DBC says "
            f"{self.length}')",
            f"    {', '.join(raws)}, = unpack_from(data)",
        ]
        for r, s in zip(raws, self.signals, strict=True):
            expr = r if s.integer else f"{r} * {s.scale!r} + {s.offset!r}"
            lines.append(f"    values[{s.name!r}] = {expr}")
        return _compile(lines, "decode_into", unpack_from=self._struct.unpack_from)

    def decode_into(self, data: bytes | bytearray, values: dict[str, float]) -> None:
        """Decodes the frame's signals into ``values`` (as ``values.update(decode(data))``)."""
        values.update(self.decode(data))


def _compile(lines: list[str], name: str, **namespace):
    exec("\n".join(lines), namespace)  # noqa: S102 - source built above from the DBC's numbers
    return namespace[name]


class Database:
    """A bus's DBC with a codec per message, looked up by name or by frame ID. Made by
    `load_file` or `from_text` and handed to whoever needs it: there is no process-wide
    database."""

    def __init__(self, db: cantools.database.Database, name: str, text: str):
        self.cantools = db
        self.name = name  # the file's name, for messages
        self.text = text  # the DBC itself, as loaded
        self.sha256 = hashlib.sha256(text.encode()).hexdigest()
        self.codecs = [FrameCodec(m) for m in db.messages]
        self.by_name = {c.name: c for c in self.codecs}
        self.by_id = {(c.frame_id, c.is_extended): c for c in self.codecs}
        self.by_standard_id = {c.frame_id: c for c in self.codecs if not c.is_extended}
        self.signal_message = {s: c.name for c in self.codecs for s in c.signal_names}

    @classmethod
    def from_text(cls, text: str, name: str = "bus.dbc") -> Database:
        """A database from the text of a DBC file; a ConfigError names what is wrong."""
        try:
            db = cantools.database.load_string(text, database_format="dbc")
        except (cantools.database.UnsupportedDatabaseFormatError, ValueError) as exc:
            raise ConfigError(f"{name}: not a DBC file cantools can read: {exc}") from None
        if not db.messages:
            raise ConfigError(f"{name}: the DBC defines no message")
        return cls(db, name, text)

    def codec(self, name: str) -> FrameCodec:
        """The codec of a message by name; a ConfigError names an unknown one."""
        try:
            return self.by_name[name]
        except KeyError:
            raise ConfigError(f"{self.name}: no message named '{name}'") from None

    def sent_by(self, node: str) -> list[FrameCodec]:
        """The codecs of the messages the DBC's node ``node`` (a ``BU_``) sends."""
        return [c for c in self.codecs if node in c.message.senders]

    def monitored_signals(self) -> list[tuple[int, str, str]]:
        """(number, signal name, unit) of the monitored signals S1..S25, in order."""
        found = []
        for m in self.cantools.messages:
            for s in m.signals:
                attr = s.dbc.attributes.get("MonitoredSignal") if s.dbc else None
                if attr is not None and attr.value:
                    found.append((int(attr.value), s.name, s.unit or ""))
        return sorted(found)

    def attribute(self, message: str, name: str, default=None):
        """A message attribute of the DBC (e.g. TableMessage)."""
        attrs = self.codec(message).message.dbc.attributes
        return attrs[name].value if name in attrs else default


def load_file(path: str | Path) -> Database:
    """The database of the DBC file at ``path`` (as cantools' ``load_file``); a ConfigError
    names the file when it cannot be read."""
    path = Path(path)
    return Database.from_text(_dbc_text(path), path.name)


def dbc_sha256(path: str | Path) -> str:
    """``load_file(path).sha256`` without parsing the file: what a cache key needs of it."""
    return hashlib.sha256(_dbc_text(Path(path)).encode()).hexdigest()


def _dbc_text(path: Path) -> str:
    """A DBC file's text: UTF-8, or else cp1252 (what CANoe writes; cantools' default)."""
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read the DBC: {exc.strerror}") from None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        return data.decode("cp1252", errors="replace")
