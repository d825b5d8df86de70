"""The generated C codec against cantools' encoding of the same DBC, as raw integers."""

from __future__ import annotations

import ctypes as C

import hypothesis.strategies as st
import pytest
from hypothesis import given

from pyhil.can.dbc import load_dbc
from pyhil.codegen.dbc_c import c_type, raw_limits

DB = load_dbc()
CTYPES = {"uint8_t": C.c_uint8, "uint16_t": C.c_uint16, "uint32_t": C.c_uint32,
          "int8_t": C.c_int8, "int16_t": C.c_int16, "int32_t": C.c_int32}


def struct_for(msg):
    return type(msg.name, (C.Structure,), {"_fields_": [(s.name, CTYPES[c_type(s)]) for s in msg.signals]})


def field_range(sig) -> tuple[int, int]:
    if sig.is_signed:
        return -(1 << (sig.length - 1)), (1 << (sig.length - 1)) - 1
    return 0, (1 << sig.length) - 1


def c_pack(lib, msg, raw: dict[str, int]) -> bytes:
    s = struct_for(msg)(**raw)
    buf = (C.c_uint8 * 8)()
    getattr(lib, f"phsb_{msg.name.lower()}_pack")(buf, C.byref(s))
    return bytes(buf)


def c_unpack(lib, msg, data: bytes) -> dict[str, int]:
    s = struct_for(msg)()
    buf = (C.c_uint8 * 8)(*data.ljust(8, b"\0"))
    getattr(lib, f"phsb_{msg.name.lower()}_unpack")(C.byref(s), buf)
    return {f: getattr(s, f) for f, _ in s._fields_}


def corner_values(sig) -> list[int]:
    lo, hi = raw_limits(sig)
    flo, fhi = field_range(sig)
    # DBC range ends, one beyond each (still inside the field), the field's ends.
    return sorted({lo, hi, max(flo, lo - 1), min(fhi, hi + 1), flo, fhi, 0 if flo <= 0 <= fhi else flo})


@pytest.mark.parametrize("msg", DB.messages, ids=lambda m: m.name)
def test_boundaries_match_cantools(lib, msg):
    for sig in msg.signals:
        for value in corner_values(sig):
            raw = {s.name: 0 if field_range(s)[0] <= 0 else field_range(s)[0] for s in msg.signals}
            raw[sig.name] = value
            expected = msg.encode(raw, scaling=False, strict=False, padding=False)
            got = c_pack(lib, msg, raw)[: msg.length]
            assert got == expected, f"{msg.name}.{sig.name}={value}"
            assert c_unpack(lib, msg, expected) == raw


@pytest.mark.parametrize("msg", DB.messages, ids=lambda m: m.name)
@given(data=st.data())
def test_random_raw_round_trip(lib, msg, data):
    raw = {s.name: data.draw(st.integers(*field_range(s)), label=s.name) for s in msg.signals}
    encoded = msg.encode(raw, scaling=False, strict=False, padding=False)
    assert c_pack(lib, msg, raw)[: msg.length] == encoded
    assert c_unpack(lib, msg, encoded) == msg.decode(encoded, decode_choices=False, scaling=False)


def test_message_table_matches_dbc(lib):
    """The generated table (id, dlc, e2e, cycle) drives the firmware's receive checks."""
    class Info(C.Structure):
        _fields_ = [("id", C.c_uint16), ("dlc", C.c_uint8), ("e2e", C.c_uint8), ("cycle_ms", C.c_uint16)]

    table = (Info * len(DB.messages)).in_dll(lib, "phsb_msgs")
    lib.phsb_msg_find.restype = C.c_int32
    lib.phsb_msg_find.argtypes = [C.c_uint32]
    for k, msg in enumerate(sorted(DB.messages, key=lambda m: m.frame_id)):
        names = {s.name for s in msg.signals}
        assert (table[k].id, table[k].dlc, table[k].cycle_ms) == (msg.frame_id, msg.length, msg.cycle_time)
        assert table[k].e2e == int({"alive_counter", "checksum"} <= names)
        assert lib.phsb_msg_find(msg.frame_id) == k
    for unknown in (0x000, 0x051, 0x7FF, 0x12345):
        assert lib.phsb_msg_find(unknown) == -1


@pytest.mark.parametrize("msg", DB.messages, ids=lambda m: m.name)
@given(data=st.data())
def test_fast_packer_encodes_as_cantools(msg, data):
    """The rig's packer (pyhil.can.codec.IntelPacker) gives cantools' bytes for every
    message, at random values, on the raw grid and half-way between (the rounding)."""
    from pyhil.can.codec import IntelPacker, signal_range

    names = [s.name for s in msg.signals]
    packer = IntelPacker.for_message(msg, names)
    assert packer is not None, "every message of the DBC is little-endian integers"
    values = []
    for s in msg.signals:
        lo, hi = signal_range(s)
        raw_lo, raw_hi = sorted(((lo - s.offset) / s.scale, (hi - s.offset) / s.scale))
        raw = data.draw(st.integers(int(raw_lo), int(raw_hi)))
        v = data.draw(st.sampled_from([raw * s.scale + s.offset, (raw + 0.5) * s.scale + s.offset,
                                       data.draw(st.floats(lo, hi))]))
        values.append(min(max(v, lo), hi))
    want = msg.encode(dict(zip(names, values, strict=True)), strict=False, padding=False)
    assert packer.pack(tuple(values)) == want
