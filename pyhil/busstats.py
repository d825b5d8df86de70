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
    """Collects frames slot by slot (10 ms) and reduces them with numpy in batches of
    BATCH_S one-second windows (numpy's per-call cost wants large arrays)."""

    BATCH_S = 10

    def __init__(self, bitrate: int, cycle_ms: dict[int, int]) -> None:
        self.bitrate = bitrate
        self.cycle_ms = cycle_ms
        self.rows: list[tuple[float, int, int, bytes]] = []  # (slot t, order, id, data)
        self._batch = 0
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

    def add(self, slot_t: float, order: int, frame_id: int, data: bytes) -> None:
        self.new_slot(slot_t)
        self.rows.append((slot_t, order, frame_id, data))

    def _flush(self) -> None:
        rows = self.rows
        n = len(rows)
        if not n:
            return
        self.rows = []
        slot = np.fromiter((r[0] for r in rows), float, n)
        order = np.fromiter((r[1] for r in rows), np.int64, n)
        ids = np.fromiter((r[2] for r in rows), np.int64, n)
        dlcs = np.fromiter((len(r[3]) for r in rows), np.int64, n)
        data = np.frombuffer(b"".join(r[3].ljust(8, b"\0") for r in rows), dtype=np.uint8).reshape(n, 8)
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
