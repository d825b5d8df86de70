"""Bus statistics like CANoe's: load per 1 s window (average, peak), frames per second,
per-identifier cycle time against the DBC, error frames.

Frame lengths are exact (bit stuffing of SOF..CRC computed on the real payload, as
pyhil.can.busload.frame_bits does for one frame), vectorised over a window's frames.
"""

from __future__ import annotations

import math

import numpy as np

from pyhil.can.busload import UNSTUFFED_TAIL_BITS

# Stuffing as a finite-state machine over chunks of bits. State: the last bit and how
# many equal bits end the stream so far (after stuffing), 0..9 as 5 * bit + (run - 1);
# state 10 is the start. For a chunk of k bits (MSB first) the tables give the state
# after it and the stuff bits inserted inside it.
_START = 10


def _chunk_tables(k: int) -> tuple[np.ndarray, np.ndarray]:
    nxt = np.zeros((11, 1 << k), dtype=np.int64)
    cnt = np.zeros((11, 1 << k), dtype=np.int64)
    for st in range(11):
        for v in range(1 << k):
            last, run = (None, 0) if st == _START else (st // 5, st % 5 + 1)
            n = 0
            for i in range(k - 1, -1, -1):
                b = (v >> i) & 1
                run = run + 1 if b == last else 1
                last = b
                if run == 5:
                    n += 1
                    last, run = 1 - b, 1
            nxt[st, v] = 5 * last + run - 1
            cnt[st, v] = n
    return nxt.astype(np.int32), cnt.astype(np.int32)


_STUFF = {k: _chunk_tables(k) for k in (3, 7, 8)}


def _crc15_table() -> np.ndarray:
    t = np.zeros(256, dtype=np.int64)
    for byte in range(256):
        crc = byte << 7
        for _ in range(8):
            crc = ((crc << 1) ^ 0x4599) if crc & 0x4000 else crc << 1
            crc &= 0x7FFF
        t[byte] = crc
    return t.astype(np.int32)


_CRC_T = _crc15_table()


def frame_bits_batch(ids: np.ndarray, dlcs: np.ndarray, data: np.ndarray) -> np.ndarray:
    """Exact bits on the wire of standard data frames; data is (N, 8) uint8.

    The 19 header bits (SOF, identifier, RTR, IDE, r0, DLC) are fed as a 3-bit chunk
    and two bytes, so CRC and stuffing run byte-wise with lookup tables."""
    ids = ids.astype(np.int32)
    dlcs = dlcs.astype(np.int32)
    header = (ids << 7) | dlcs  # 19 bits: SOF = 0, ID, RTR = IDE = r0 = 0, DLC
    chunks = [((header >> 16) & 0x7, 3), ((header >> 8) & 0xFF, 8), (header & 0xFF, 8)]
    crc = np.zeros(ids.size, dtype=np.int32)
    state = np.full(ids.size, _START, dtype=np.int32)
    stuffed = np.zeros(ids.size, dtype=np.int32)

    def feed(value: np.ndarray, k: int, active: np.ndarray | None = None) -> None:
        nonlocal state, stuffed
        nxt, cnt = _STUFF[k]
        if active is None:
            stuffed = stuffed + cnt[state, value]
            state = nxt[state, value]
        else:
            stuffed = stuffed + np.where(active, cnt[state, value], 0)
            state = np.where(active, nxt[state, value], state)

    # CRC over the header: 3 bits one at a time, then two bytes.
    for i in range(2, -1, -1):
        bit = (header >> (16 + i)) & 1
        crc = ((crc << 1) & 0x7FFF) ^ np.where(((crc >> 14) & 1) ^ bit, 0x4599, 0)
    for value, k in chunks:
        if k == 8:
            crc = ((crc << 8) & 0x7FFF) ^ _CRC_T[((crc >> 7) ^ value) & 0xFF]
        feed(value, k)
    d = data.astype(np.int32)
    for i in range(8):
        active = dlcs > i
        if not active.any():
            break
        byte = d[:, i]
        crc = np.where(active, ((crc << 8) & 0x7FFF) ^ _CRC_T[((crc >> 7) ^ byte) & 0xFF], crc)
        feed(byte, 8, active)
    feed((crc >> 7) & 0xFF, 8)
    feed(crc & 0x7F, 7)
    return (34 + 8 * dlcs + stuffed + UNSTUFFED_TAIL_BITS).astype(np.int64)


class BusStats:
    """Collects frames slot by slot (10 ms) and reduces them with numpy in batches of
    BATCH_S one-second windows (numpy's per-call cost wants large arrays)."""

    BATCH_S = 10

    def __init__(self, bitrate: int, cycle_ms: dict[int, int]) -> None:
        self.bitrate = bitrate
        self.cycle_ms = cycle_ms
        self.rows: list[tuple[float, int, int, bytes]] = []  # (slot t, order, id, data)
        self._batch = 0
        self._pad = {n: bytes(8 - n) for n in range(9)}
        self.window_load_pct: list[float] = []
        self.window_frames: list[int] = []
        self._last_start: dict[int, float] = {}
        self._iv: dict[int, list[float]] = {}  # id -> [count, sum, sumsq, min, max]
        self.error_frames = 0  # the simulated bus has no error model: always 0
        self.frames = 0

    def new_slot(self, slot_t: float) -> None:
        """Call once per 10 ms slot before appending its frames to `rows` as
        (slot t, order, id, data): order 0 = queued at the slot start, 1 = queued after
        the controller's task."""
        b = int(slot_t) // self.BATCH_S
        if b != self._batch:
            self._flush()
            self._batch = b

    def add_many(self, slot_t: float, order: int, frames: list) -> None:
        """Frames of one slot and order: (identifier, payload, ...) tuples; the
        identifier's flag bits (SocketCAN's EFF/RTR) are dropped."""
        if frames:
            self.new_slot(slot_t)
            self.rows.extend([(slot_t, order, f[0] & 0x1FFFFFFF, f[1]) for f in frames])

    def _flush(self) -> None:
        rows = self.rows
        n = len(rows)
        if not n:
            return
        self.rows = []
        slot_l, order_l, ids_l, data_l = zip(*rows, strict=True)
        slot = np.array(slot_l)
        order = np.array(order_l, dtype=np.int64)
        ids = np.array(ids_l, dtype=np.int64)
        dlcs = np.array([len(x) for x in data_l], dtype=np.int64)
        pad = self._pad
        data = np.frombuffer(b"".join([x + pad[len(x)] for x in data_l]), dtype=np.uint8).reshape(n, 8)
        bits = frame_bits_batch(ids, dlcs, data)
        win = np.floor(slot + 1e-9).astype(np.int64)
        w0 = int(win.min())
        per_win_bits = np.bincount(win - w0, weights=bits)
        per_win_frames = np.bincount(win - w0)
        for w in range(per_win_bits.size):
            idx = w0 + w
            while len(self.window_load_pct) <= idx:
                self.window_load_pct.append(0.0)
                self.window_frames.append(0)
            self.window_load_pct[idx] += 100.0 * float(per_win_bits[w]) / self.bitrate
            self.window_frames[idx] += int(per_win_frames[w])
        self.frames += n
        # Transmission start: frames queued together are sent back to back by
        # arbitration (lower identifier first); the controller's replies queue behind
        # what it read. A slot's traffic (about 2 ms) never spills into the next slot.
        key = np.lexsort((ids, order, slot))
        dur = bits[key] / self.bitrate
        slot_k = slot[key]
        first = np.r_[True, slot_k[1:] != slot_k[:-1]]
        csum = np.cumsum(dur)
        base = np.maximum.accumulate(np.where(first, csum - dur, 0.0))
        start = slot_k + (csum - dur - base)
        ids_k = ids[key]
        for fid in np.unique(ids_k):
            t = start[ids_k == fid]
            prev = self._last_start.get(int(fid))
            t_all = np.r_[prev, t] if prev is not None else t
            self._last_start[int(fid)] = float(t[-1])
            if t_all.size < 2:
                continue
            dt = np.diff(t_all) * 1000.0
            acc = self._iv.setdefault(int(fid), [0, 0.0, 0.0, math.inf, 0.0])
            acc[0] += dt.size
            acc[1] += float(dt.sum())
            acc[2] += float((dt * dt).sum())
            acc[3] = min(acc[3], float(dt.min()))
            acc[4] = max(acc[4], float(dt.max()))

    def result(self, names: dict[int, str]) -> dict:
        self._flush()
        # The last window is usually partial: leave it out of the load figures.
        loads = self.window_load_pct[:-1] if len(self.window_load_pct) > 1 else self.window_load_pct
        fps = self.window_frames[:-1] if len(self.window_frames) > 1 else self.window_frames
        per_id = {}
        for fid, (cnt, s, sq, lo, hi) in sorted(self._iv.items()):
            mean = s / cnt
            per_id[f"0x{fid:03X}"] = {
                "name": names.get(fid, "?"),
                "dbc_cycle_ms": self.cycle_ms.get(fid),
                "mean_ms": round(mean, 4),
                "std_ms": round(math.sqrt(max(sq / cnt - mean * mean, 0.0)), 4),
                "min_ms": round(lo, 4),
                "max_ms": round(hi, 4),
                "count": int(cnt) + 1,
            }
        return {
            "bitrate_bps": self.bitrate,
            "windows": len(loads),
            "load_avg_pct": round(float(np.mean(loads)), 3) if loads else 0.0,
            "load_peak_pct": round(float(np.max(loads)), 3) if loads else 0.0,
            "frames_per_s_avg": round(float(np.mean(fps)), 2) if fps else 0.0,
            "frames": self.frames,
            "error_frames": self.error_frames,
            "per_id": per_id,
            "load_per_window_pct": [round(x, 3) for x in loads],
        }
