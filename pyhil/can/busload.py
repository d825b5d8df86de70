"""CAN frame lengths on the wire and bus load, as CANoe's bus statistics count them.

A classic frame's length is counted from SOF through the CRC with exact bit stuffing,
plus the 13 bits that are never stuffed: CRC delimiter, ACK slot, ACK delimiter, 7 bits
of EOF and 3 bits of interframe space.
"""

from __future__ import annotations

import sys
from pathlib import Path

from pyhil.can.dbc import DEFAULT_DBC, load_dbc

UNSTUFFED_TAIL_BITS = 13


def _crc15(bits: list[int]) -> int:
    crc = 0
    for b in bits:
        nxt = b ^ ((crc >> 14) & 1)
        crc = (crc << 1) & 0x7FFF
        if nxt:
            crc ^= 0x4599
    return crc


def frame_bits(frame_id: int, data: bytes, extended: bool = False) -> int:
    """Exact length in bits of a data frame with this identifier and payload."""
    if extended:
        raise ValueError("only 11-bit identifiers are used on this bus")
    bits = [0]  # SOF
    bits += [(frame_id >> (10 - i)) & 1 for i in range(11)]
    bits += [0, 0, 0]  # RTR, IDE, r0
    dlc = len(data)
    bits += [(dlc >> (3 - i)) & 1 for i in range(4)]
    for byte in data:
        bits += [(byte >> (7 - i)) & 1 for i in range(8)]
    crc = _crc15(bits)
    bits += [(crc >> (14 - i)) & 1 for i in range(15)]
    stuffed, run, last = 0, 0, None
    for b in bits:
        if b == last:
            run += 1
        else:
            run, last = 1, b
        if run == 5:
            stuffed += 1
            run, last = 1, 1 - b  # the stuff bit starts a new run
    return len(bits) + stuffed + UNSTUFFED_TAIL_BITS


def worst_case_bits(dlc: int) -> int:
    """Upper bound for an 11-bit frame (Davis et al., 2007): 34 + 8n stuffable bits."""
    return 8 * dlc + 47 + (34 + 8 * dlc - 1) // 4


def periodic_load(dbc: Path | str | None = None, bitrate: int = 500_000) -> dict[str, float]:
    """Bus load of the DBC's periodic traffic: worst-case stuffing and all-zero payloads."""
    db = load_dbc(dbc or DEFAULT_DBC)
    worst = sum(worst_case_bits(m.length) * 1000.0 / m.cycle_time for m in db.messages)
    zeros = sum(frame_bits(m.frame_id, bytes(m.length)) * 1000.0 / m.cycle_time for m in db.messages)
    fps = sum(1000.0 / m.cycle_time for m in db.messages)
    return {
        "messages": len(db.messages),
        "frames_per_s": fps,
        "load_worst_pct": 100.0 * worst / bitrate,
        "load_zero_payload_pct": 100.0 * zeros / bitrate,
    }


def print_report(dbc: Path | None = None) -> int:
    r = periodic_load(dbc)
    print(f"{r['messages']} messages, {r['frames_per_s']:.0f} frames/s at 500 kbit/s")
    print(f"load, worst-case stuffing: {r['load_worst_pct']:.2f} %")
    print(f"load, zero payloads (exact stuffing): {r['load_zero_payload_pct']:.2f} %")
    return 0 if r["load_worst_pct"] <= 30.0 else 1


if __name__ == "__main__":
    sys.exit(print_report())
