"""Applying a scenario's faults in the rig's sending path (pyhil/rig/nodes.py).

The rig's nodes (RigNodes) build each 10 ms slot's block of rig frames; `FaultInjector.frames` turns it
into what the bus delivers, the same for `--bus sim` and over python-can (virtual,
socketcan), so a fault scenario means the same thing on every transport. Controller and
rig faults are events the nodes act on (`events`).

Time: slot k starts at 10 k ms; its frames are due then. A frame delayed by d ms
arrives at 10 k + d and joins the block of slot floor((10 k + d) / 10): the
controller's task runs once per slot, so below 10 ms a delay only changes the order
within a slot. Frames of a block are in arrival order, ties in sending order.
Everything random comes from one seeded generator per fault: runs repeat exactly.
"""

from __future__ import annotations

import heapq
import math
import random
from collections.abc import Iterable

from cantools.database.can import Database

from pyhil.can.e2e import seal
from pyhil.rig.faultspec import FaultSpec

STEP_MS = 10
Frame = tuple[int, bytes]
Item = tuple[int, float, int, bytes]  # (arrival ms, sequence, id, data)

# Events the rig's nodes act on at the start of a slot.
CONTROLLER_DOWN, CONTROLLER_UP, CONTROLLER_RESET = "controller_down", "controller_up", "controller_reset"
RIG_DOWN, RIG_UP = "rig_down", "rig_up"


def slot_of(t_s: float) -> int:
    return int(round(t_s * 1000.0 / STEP_MS))


def _counter(data: bytes) -> int:
    return data[-2] >> 4


def _resealed(fid: int, data: bytes | bytearray, counter: int) -> bytes:
    return bytes(seal(fid, bytearray(data), counter))


class _Signal:
    """Raw access to one Intel-order signal of a payload."""

    def __init__(self, sig) -> None:
        self.start, self.length, self.signed = sig.start, sig.length, sig.is_signed
        self.scale, self.offset = sig.scale, sig.offset
        self.mask = (1 << sig.length) - 1
        self.lo = -(1 << (sig.length - 1)) if sig.is_signed else 0
        self.hi = (1 << (sig.length - 1)) - 1 if sig.is_signed else self.mask

    def read(self, data: bytes) -> int:
        raw = (int.from_bytes(data, "little") >> self.start) & self.mask
        return raw - (1 << self.length) if self.signed and raw > self.hi else raw

    def write(self, data: bytes, raw: int) -> bytes:
        raw = min(max(raw, self.lo), self.hi) & self.mask
        v = int.from_bytes(data, "little") & ~(self.mask << self.start)
        return (v | (raw << self.start)).to_bytes(len(data), "little")


class _Active:
    """One frame-level fault while it runs: transforms the frames of its identifiers."""

    def __init__(self, spec: FaultSpec, db: Database) -> None:
        self.spec = spec
        self.kind = spec.kind
        self.ids = frozenset(spec.frame_ids)
        self.k0 = slot_of(spec.start_s)
        self.k1 = math.inf if spec.end_s is None else slot_of(spec.end_s)
        p = spec.params
        self.p = p
        self.seen: dict[int, int] = {}  # frames seen while active, per identifier
        self.rng = random.Random(p.get("seed", 1))
        self.first_counter: dict[int, int] = {}
        self.held: dict[int, Item] = {}  # reorder: the frame waiting for its successor
        self.sig = None
        if spec.kind == "value":
            msg = db.get_message_by_frame_id(spec.frame_ids[0])
            self.sig = _Signal(msg.get_signal_by_name(p["signal"]))
        self.dlc = {fid: db.get_message_by_frame_id(fid).length for fid in spec.frame_ids}

    def on(self, k: int) -> bool:
        return self.k0 <= k < self.k1

    def apply(self, item: Item) -> list[Item]:
        t, seq, fid, data = item
        n = self.seen[fid] = self.seen.get(fid, 0) + 1
        kind, p = self.kind, self.p
        if kind == "silence":
            return []
        if kind == "loss":
            if p["count"] is not None and n > p["count"] * p["every_n"]:
                return [item]
            return [] if (n - 1) % p["every_n"] == 0 else [item]
        if kind == "delay":
            jitter = p["jitter_ms"]
            d = p["delay_ms"] + (self.rng.uniform(-jitter, jitter) if jitter else 0.0)
            return [(t + max(0, int(round(d))), seq, fid, data)]
        if kind == "duplicate":
            return [item, item] if (n - 1) % p["every_n"] == 0 else [item]
        if kind == "reorder":
            prev = self.held.pop(fid, None)
            if prev is None:
                self.held[fid] = item
                return []
            return [item, (t, seq + 0.5, fid, prev[3])]  # the newer first, then the older
        c = _counter(data)
        if kind == "counter_freeze":
            return [(t, seq, fid, _resealed(fid, data, self.first_counter.setdefault(fid, c)))]
        if kind == "counter_jump":
            c0 = self.first_counter.setdefault(fid, c)
            return [(t, seq, fid, _resealed(fid, data, (c0 + (n - 1) * p["step"]) & 0x0F))]
        if kind == "crc":
            return [(t, seq, fid, data[:-1] + bytes((data[-1] ^ p["xor"],)))]
        if kind == "dlc":
            want = self.dlc[fid] - 1 if p["dlc"] is None else p["dlc"]
            return [(t, seq, fid, data[:want] if want <= len(data) else data + bytes(want - len(data)))]
        if kind == "value":
            sig = self.sig
            if p["raw"] is not None:
                raw = p["raw"]
            elif p["value"] is not None:
                raw = round((p["value"] - sig.offset) / sig.scale)
            else:
                raw = sig.read(data) + round(p["offset"] / sig.scale)
            return [(t, seq, fid, _resealed(fid, sig.write(data, raw), c))]
        raise AssertionError(kind)  # faultspec admits no other kind

    def flush(self) -> list[Item]:
        """At its end: frames it still holds (reorder) go out."""
        out = list(self.held.values())
        self.held.clear()
        return out


class FaultInjector:
    """A scenario's faults, applied slot by slot."""

    def __init__(self, faults: Iterable[FaultSpec], db: Database) -> None:
        self.specs = tuple(faults)
        self._frame = [_Active(f, db) for f in self.specs if f.frame_ids]
        self._ended: set[int] = set()
        self._pending: list[Item] = []  # a heap of frames on their way
        self._seq = 0
        self._events: dict[int, list[str]] = {}
        for f in self.specs:
            k0 = slot_of(f.start_s)
            k1 = None if f.end_s is None else slot_of(f.end_s)
            if f.kind == "controller_stop":
                self._add(k0, CONTROLLER_DOWN)
            elif f.kind == "controller_restart":
                if k1 is None or k1 == k0:
                    self._add(k0, CONTROLLER_RESET)
                else:
                    self._add(k0, CONTROLLER_DOWN)
                    self._add(k1, CONTROLLER_UP)
            elif f.kind == "rig_restart":
                self._add(k0, RIG_DOWN)
                self._add(k1, RIG_UP)

    def _add(self, k: int | None, event: str) -> None:
        if k is not None:
            self._events.setdefault(k, []).append(event)

    def events(self, k: int) -> list[str]:
        """Controller and rig events at the start of slot k, in file order."""
        return self._events.get(k, [])

    def frames(self, k: int, block: list[Frame]) -> list[Frame]:
        """The frames the bus delivers in slot k, given those the nodes sent."""
        active = [a for a in self._frame if a.on(k)]
        released: list[Item] = []
        for i, a in enumerate(self._frame):
            if i not in self._ended and k >= a.k1:
                self._ended.add(i)
                released.extend((10 * k, s, fid, d) for _, s, fid, d in a.flush())
        if not active and not self._pending and not released:
            return block
        t = STEP_MS * k
        out: list[Item] = released
        for fid, data in block:
            items = [(t, self._seq, fid, data)]
            self._seq += 1
            for a in active:
                if fid in a.ids:
                    items = [r for it in items for r in a.apply(it)]
            out.extend(items)
        horizon = t + STEP_MS
        for it in out:
            heapq.heappush(self._pending, it)
        block = []
        pending = self._pending
        while pending and pending[0][0] < horizon:
            _, _, fid, data = heapq.heappop(pending)
            block.append((fid, data))
        return block
