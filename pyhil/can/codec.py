"""Encoding and decoding the rig's frames with cantools, from the one DBC.

`FrameCodec.encode` takes physical values and returns a sealed payload (alive counter
and checksum filled in for protected messages); `decode` returns physical values.

Range: every signal has a physical range, the DBC's [min|max] within what its raw bits
hold (`signal_range`). A value outside it is never sent silently (cantools with
strict=False would send SoC 250 % as it comes, and raise OverflowError past the raw
bits): by default `encode` raises EncodeRangeError; a codec made with
`out_of_range="saturate"` sends the range's end instead, one that allows it
(`"allow"`, test benches sending broken sensors on purpose) sends the value if its raw
bits hold it; both count each such signal in `range_errors`.
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path

from cantools.database.can import Database, Message, Signal

from pyhil.can.dbc import CHECKSUM, COUNTER, DEFAULT_DBC, is_e2e, load_dbc
from pyhil.can.e2e import seal
from pyhil.errors import UserError

OUT_OF_RANGE = ("raise", "saturate", "allow")


class EncodeRangeError(UserError):
    """A value outside its signal's range, with where and what the range is."""


def raw_range(sig: Signal) -> tuple[int, int]:
    """What the signal's raw bits hold."""
    if sig.is_signed:
        return -(1 << (sig.length - 1)), (1 << (sig.length - 1)) - 1
    return 0, (1 << sig.length) - 1


def signal_range(sig: Signal) -> tuple[float, float]:
    """The signal's physical range: the DBC's [min|max] within what its raw bits hold."""
    lo_raw, hi_raw = raw_range(sig)
    a, b = lo_raw * sig.scale + sig.offset, hi_raw * sig.scale + sig.offset
    lo, hi = min(a, b), max(a, b)
    if sig.minimum is not None:
        lo = max(lo, sig.minimum)
    if sig.maximum is not None:
        hi = min(hi, sig.maximum)
    return lo, hi


def _describe(msg: Message, sig: Signal, value: float, lo: float, hi: float) -> str:
    unit = f" {sig.unit}" if sig.unit else ""
    return f"{msg.name}.{sig.name} = {value:g}{unit} outside its range [{lo:g}, {hi:g}]{unit}"


class IntelPacker:
    """Packs physical values of some signals of one message (the others zero) as
    cantools' `encode(strict=False, padding=False)` does, with integer arithmetic:
    the rig encodes thousands of frames per simulated second, and cantools' general
    path cost a tenth of the lockstep's time under emulation. Only for messages of
    little-endian integer signals (`for_message` gives None otherwise); the values must
    be in range (SignalRanges.check first)."""

    def __init__(self, msg: Message, names: tuple[str, ...] | list[str]) -> None:
        self.length = msg.length
        self.fields = []
        for n in names:
            s = msg.get_signal_by_name(n)
            self.fields.append((s.start, (1 << s.length) - 1, s.conversion.numeric_scaled_to_raw))

    @staticmethod
    def for_message(msg: Message, names: tuple[str, ...] | list[str]) -> IntelPacker | None:
        if msg.is_multiplexed() or any(s.byte_order != "little_endian" or s.is_float for s in msg.signals):
            return None
        return IntelPacker(msg, names)

    def pack(self, values: tuple) -> bytes:
        word = 0
        for v, (start, mask, to_raw) in zip(values, self.fields, strict=True):
            word |= (to_raw(v) & mask) << start  # cantools' own scaling and rounding
        return word.to_bytes(self.length, "little")


class SignalRanges:
    """The ranges of some signals of one message, in a fixed order, to check value
    tuples quickly (the rig's nodes encode thousands of frames per simulated second)."""

    def __init__(self, msg: Message, names: tuple[str, ...] | list[str]) -> None:
        self.msg = msg
        self.signals = [msg.get_signal_by_name(n) for n in names]
        self.limits = [signal_range(s) for s in self.signals]
        self.raw_limits = [tuple(x * s.scale + s.offset for x in raw_range(s)) for s in self.signals]

    def check(self, values: tuple, mode: str) -> tuple[tuple, tuple[str, ...]]:
        """(the values to encode, the names of the signals that were out of range)."""
        bad: list[str] = []
        out = list(values)
        for i, (v, (lo, hi)) in enumerate(zip(values, self.limits, strict=True)):
            if lo <= v <= hi:
                continue
            sig = self.signals[i]
            if mode == "raise" or v != v:  # NaN fits no range
                raise EncodeRangeError(_describe(self.msg, sig, v, lo, hi))
            bad.append(sig.name)
            if mode == "saturate":
                out[i] = lo if v < lo else hi
            else:
                rlo, rhi = sorted(self.raw_limits[i])
                if not rlo <= v <= rhi:
                    raise EncodeRangeError(_describe(self.msg, sig, v, rlo, rhi) + " (its raw bits)")
        return (tuple(out) if bad else values), tuple(bad)


class FrameCodec:
    def __init__(self, db: Database | None = None, dbc: Path | str = DEFAULT_DBC,
                 out_of_range: str = "raise") -> None:
        if out_of_range not in OUT_OF_RANGE:
            raise ValueError(f"out_of_range {out_of_range!r}: one of {', '.join(OUT_OF_RANGE)}")
        self.db = db if db is not None else load_dbc(dbc)
        self.out_of_range = out_of_range
        self.range_errors: Counter[str] = Counter()  # "message.signal" -> values out of range
        self._counters: dict[int, int] = {}
        self._by_name = {m.name: m for m in self.db.messages}
        self._e2e = {m.frame_id: is_e2e(m) for m in self.db.messages}
        self._ranges: dict[str, SignalRanges] = {}

    def message(self, name: str):
        return self._by_name[name]

    def encode(self, name: str, signals: dict[str, float], counter: int | None = None) -> tuple[int, bytes]:
        msg = self._by_name[name]
        ranges = self._ranges.get(name)
        if ranges is None:
            ranges = self._ranges[name] = SignalRanges(msg, [s.name for s in msg.signals])
        names = [s.name for s in msg.signals]
        checked, bad = ranges.check(tuple(signals.get(n, 0) for n in names), self.out_of_range)
        for sig in bad:
            self.range_errors[f"{name}.{sig}"] += 1
        payload = bytearray(msg.encode(dict(zip(names, checked, strict=True)), strict=False, padding=False))
        if self._e2e[msg.frame_id]:
            if counter is None:
                counter = self._counters.get(msg.frame_id, 0)
                self._counters[msg.frame_id] = (counter + 1) & 0x0F
            seal(msg.frame_id, payload, counter)
        return msg.frame_id, bytes(payload)

    def decode(self, frame_id: int, data: bytes) -> dict[str, float]:
        msg = self.db.get_message_by_frame_id(frame_id)
        out = msg.decode(data, decode_choices=False, scaling=True)
        out.pop(COUNTER, None)
        out.pop(CHECKSUM, None)
        return dict(out)
