"""Bus statistics like CANoe's: load per 1 s window (average, peak), frames per second,
per-identifier cycle time against the DBC, error frames.

Frame lengths are exact (bit stuffing of SOF..CRC computed on the real payload, as
pyhil.busload.frame_bits does for one frame), vectorised over a window's frames.
"""

from __future__ import annotations

import math

import numpy as np

from .busload import UNSTUFFED_TAIL_BITS


def frame_bits_batch(ids: np.ndarray, dlcs: np.ndarray, data: np.ndarray) -> np.ndarray:
    """Exact bits on the wire of standard data frames; data is (N, 8) uint8."""
    n = ids.size
    head = np.zeros((n, 19), dtype=np.uint8)  # SOF, 11 ID bits, RTR, IDE, r0, 4 DLC bits
    for i in range(11):
        head[:, 1 + i] = (ids >> (10 - i)) & 1
    for i in range(4):
        head[:, 15 + i] = (dlcs >> (3 - i)) & 1
    payload = np.unpackbits(data.astype(np.uint8), axis=1)  # MSB first, (N, 64)
    bits = np.concatenate([head, payload], axis=1)
    length = 19 + 8 * dlcs.astype(np.int64)  # bits before the CRC
    # CRC-15 over the first `length` bits of each row.
    crc = np.zeros(n, dtype=np.int64)
    for pos in range(bits.shape[1]):
        active = pos < length
        nxt = bits[:, pos] ^ ((crc >> 14) & 1)
        new = (crc << 1) & 0x7FFF
        new = np.where(nxt == 1, new ^ 0x4599, new)
        crc = np.where(active, new, crc)
    crc_bits = np.stack([(crc >> (14 - i)) & 1 for i in range(15)], axis=1).astype(np.uint8)
    total = length + 15
    # Lay the CRC right after each frame's own data.
    full = np.zeros((n, 19 + 64 + 15), dtype=np.uint8)
    full[:, : bits.shape[1]] = bits
    rows = np.arange(n)[:, None]
    full[rows, length[:, None] + np.arange(15)[None, :]] = crc_bits
    # Stuffing scan.
    stuffed = np.zeros(n, dtype=np.int64)
    run = np.zeros(n, dtype=np.int64)
    last = np.full(n, 2, dtype=np.int64)
    for pos in range(full.shape[1]):
        active = pos < total
        b = full[:, pos].astype(np.int64)
        same = b == last
        run = np.where(active, np.where(same, run + 1, 1), run)
        last = np.where(active, b, last)
        hit = active & (run == 5)
        stuffed += hit
        run = np.where(hit, 1, run)
        last = np.where(hit, 1 - b, last)
    return total + stuffed + UNSTUFFED_TAIL_BITS


class BusStats:
    """Collects frames slot by slot (10 ms); reduces each 1 s window with numpy."""

    def __init__(self, bitrate: int, cycle_ms: dict[int, int]) -> None:
        self.bitrate = bitrate
        self.cycle_ms = cycle_ms
        self._pending: list[tuple[float, int, int, bytes]] = []  # slot time, order, id, data
        self._window = 0
        self.window_load_pct: list[float] = []
        self.window_frames: list[int] = []
        self._last_start: dict[int, float] = {}
        self._iv: dict[int, list[float]] = {}  # id -> [count, sum, sumsq, min, max]
        self.error_frames = 0
        self.frames = 0

    def add(self, slot_t: float, order: int, frame_id: int, data: bytes) -> None:
        w = int(slot_t)
        if w != self._window:
            self._flush()
            self._window = w
        self._pending.append((slot_t, order, frame_id, data))

    def _flush(self) -> None:
        rows = self._pending
        if not rows:
            self.window_load_pct.append(0.0)
            self.window_frames.append(0)
            return
        self._pending = []
        n = len(rows)
        slot = np.fromiter((r[0] for r in rows), float, n)
        order = np.fromiter((r[1] for r in rows), np.int64, n)
        ids = np.fromiter((r[2] for r in rows), np.int64, n)
        dlcs = np.fromiter((len(r[3]) for r in rows), np.int64, n)
        data = np.zeros((n, 8), dtype=np.uint8)
        for i, r in enumerate(rows):
            data[i, : len(r[3])] = np.frombuffer(r[3], dtype=np.uint8)
        bits = frame_bits_batch(ids, dlcs, data)
        self.window_load_pct.append(100.0 * float(bits.sum()) / self.bitrate)
        self.window_frames.append(n)
        self.frames += n
        # Transmission start times: queued at the slot start, won by arbitration (lower
        # identifier first); the controller's replies queue behind the frames it read.
        idx = np.lexsort((ids, order, slot))
        dur = bits[idx] / self.bitrate
        slot_sorted = slot[idx]
        start = np.empty(n)
        t_free = -1.0
        for j in range(n):
            s = slot_sorted[j]
            begin = s if s > t_free else t_free
            start[j] = begin
            t_free = begin + dur[j]
        for j, fid in zip(idx, start, strict=True):
            fid_id = int(ids[j])
            prev = self._last_start.get(fid_id)
            if prev is not None:
                dt = (fid - prev) * 1000.0
                acc = self._iv.setdefault(fid_id, [0, 0.0, 0.0, math.inf, 0.0])
                acc[0] += 1
                acc[1] += dt
                acc[2] += dt * dt
                acc[3] = min(acc[3], dt)
                acc[4] = max(acc[4], dt)
            self._last_start[fid_id] = float(fid)

    def result(self, names: dict[int, str]) -> dict:
        self._flush()
        loads = self.window_load_pct[:-1] if len(self.window_load_pct) > 1 else self.window_load_pct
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
                "count": cnt + 1,
            }
        fps = self.window_frames[:-1] if len(self.window_frames) > 1 else self.window_frames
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
