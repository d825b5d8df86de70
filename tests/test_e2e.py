"""Checksum and counter: Python (the rig) and C (the firmware) agree."""

from __future__ import annotations

import ctypes as C

import hypothesis.strategies as st
from hypothesis import given

from pyhil.can.e2e import crc8_j1850, frame_checksum, seal


def test_crc8_check_value():
    assert crc8_j1850(b"123456789") == 0x4B  # CRC-8/SAE-J1850 catalogue check value


@given(fid=st.integers(0, 0x7FF), payload=st.binary(min_size=2, max_size=8))
def test_c_and_python_checksums_agree(lib, fid, payload):
    lib.vcu_e2e_checksum.restype = C.c_uint8
    lib.vcu_e2e_checksum.argtypes = [C.c_uint32, C.c_char_p, C.c_uint8]
    assert lib.vcu_e2e_checksum(fid, payload, len(payload)) == frame_checksum(fid, payload)


@given(counter=st.integers(0, 15), payload=st.binary(min_size=2, max_size=8))
def test_seal_places_counter_and_checksum(counter, payload):
    sealed = seal(0x110, bytearray(payload), counter)
    assert sealed[-2] >> 4 == counter and sealed[-2] & 0x0F == payload[-2] & 0x0F
    assert sealed[-1] == frame_checksum(0x110, sealed)
