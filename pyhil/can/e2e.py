"""End-to-end protection of safety-relevant frames: CRC-8 SAE J1850 and alive counter.

The firmware implements the same (firmware/vcu_c/core/vcu_e2e.c); tests compare both.
"""

from __future__ import annotations


def _table() -> tuple[int, ...]:
    out = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        out.append(crc)
    return tuple(out)


_CRC8_TABLE = _table()


def crc8_j1850(data: bytes | bytearray, crc: int = 0xFF) -> int:
    """CRC-8 SAE J1850: poly 0x1D, init 0xFF, final XOR 0xFF."""
    for b in data:
        crc = _CRC8_TABLE[crc ^ b]
    return crc ^ 0xFF


def frame_checksum(frame_id: int, payload: bytes | bytearray) -> int:
    """Checksum over the identifier and every byte before the checksum (the last)."""
    return crc8_j1850(bytes((frame_id & 0xFF, (frame_id >> 8) & 0xFF)) + bytes(payload[:-1]))


def seal(frame_id: int, payload: bytearray, counter: int) -> bytearray:
    """Write the 4-bit counter (high nibble of the byte before the checksum's) and
    the checksum into an encoded payload, in place."""
    i = len(payload) - 2
    payload[i] = (payload[i] & 0x0F) | ((counter & 0x0F) << 4)
    payload[-1] = frame_checksum(frame_id, payload)
    return payload
