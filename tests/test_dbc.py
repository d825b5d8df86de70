"""The CAN database: loads cleanly, follows the bus rules, keeps the load under 30 %."""

from __future__ import annotations

import logging
import re
import warnings
from pathlib import Path

import cantools

from pyhil.can.busload import frame_bits, periodic_load, worst_case_bits
from pyhil.can.dbc import DEFAULT_DBC, REQUIRED, REQUIRED_E2E, is_e2e, load_dbc

ROOT = Path(__file__).resolve().parent.parent


def test_loads_without_warnings(caplog):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with caplog.at_level(logging.WARNING):
            db = cantools.database.load_file(str(DEFAULT_DBC), strict=True)
    assert not caplog.records
    assert db.buses and db.buses[0].baudrate == 500_000


def test_every_message_periodic_and_11_bit():
    db = load_dbc()
    for m in db.messages:
        assert m.cycle_time and m.cycle_time > 0
        assert not m.is_extended_frame and m.frame_id <= 0x7FF
        for s in m.signals:
            assert s.minimum is not None and s.maximum is not None, f"{m.name}.{s.name} range"


def test_safety_relevant_frames_are_protected():
    db = load_dbc()
    protected = {m.name for m in db.messages if is_e2e(m)}
    assert {
        "VCU_PtCmd",
        "VCU_AuxCmd",
        "DRV_Pedal",
        "CHS_Speed",
        "TMC_Status",
        "TMC_Limits",
        "ISG_Status",
        "ISG_Limits",
        "ECU_Status",
        "BMS_Status",
        "BMS_Limits",
    } <= protected


def test_ids_ordered_by_priority():
    db = load_dbc()
    ids = {m.name: m.frame_id for m in db.messages}
    # Pacing first, then the controller's commands, driver inputs, then feedback, diagnostics last.
    assert ids["RIG_Sync"] < ids["VCU_PtCmd"] < ids["DRV_Pedal"] < ids["TMC_Status"] < ids["VCU_Status"]


def test_frame_bits_known_values():
    # No stuffing possible in 0x55 payloads beyond the header/CRC; all-zero maximises it.
    assert frame_bits(0x000, bytes(8)) <= worst_case_bits(8) == 135
    assert 111 <= frame_bits(0x123, bytes([0x55] * 8)) <= 115
    assert worst_case_bits(0) == 55


def test_periodic_load_at_most_30_percent():
    r = periodic_load()
    assert r["load_worst_pct"] <= 30.0
    assert r["load_zero_payload_pct"] <= r["load_worst_pct"]
    assert r["load_worst_pct"] > 10.0, "the traffic is real, not empty"


def test_vectorised_frame_bits_equal_the_scalar_count():
    import random

    import numpy as np

    from pyhil.can.busstats import frame_bits_batch

    rng = random.Random(7)
    rows = [
        (
            rng.randrange(0x800),
            bytes(rng.choice([0, 0xFF, rng.randrange(256)]) for _ in range(rng.randrange(9))),
        )
        for _ in range(3000)
    ]
    ids = np.array([r[0] for r in rows])
    dlcs = np.array([len(r[1]) for r in rows])
    data = np.zeros((len(rows), 8), np.uint8)
    for i, (_, d) in enumerate(rows):
        data[i, : len(d)] = list(d)
    assert frame_bits_batch(ids, dlcs, data).tolist() == [frame_bits(i, d) for i, d in rows]


def test_required_names_are_the_ones_the_code_uses():
    """REQUIRED (what a user's DBC must keep) lists only what the core or the rig names,
    and every message the core decodes or sends: the list may not grow stale either way."""
    code = "\n".join(
        p.read_text()
        for d in ("firmware/vcu_c/core", "firmware/vcu_c/port", "pyhil")
        for p in sorted((ROOT / d).rglob("*"))
        if p.suffix in (".c", ".h", ".py") and "gen" not in p.relative_to(ROOT).parts and p.name != "dbc.py"
    )
    for msg, signals in REQUIRED.items():
        assert re.search(rf"\b(PHSB_{msg.upper()}_|phsb_{msg.lower()}_|\"{msg}\")", code), msg
        for sig in signals:
            assert re.search(rf"\b{sig}\b", code), f"{msg}.{sig}"
    assert set(REQUIRED) == {m.name for m in load_dbc().messages}
    assert {m.name for m in load_dbc().messages if is_e2e(m)} == REQUIRED_E2E


def test_a_value_table_of_a_removed_signal_says_where_and_what_to_do(tmp_path):
    """Deleting a signal by hand leaves its VAL_ line; cantools' message named neither
    the line nor the fix."""
    import pytest

    from pyhil.can.dbc import DbcError

    lines = DEFAULT_DBC.read_text().splitlines()
    kept = [ln for ln in lines if not ln.lstrip().startswith("SG_ series_sub ")]
    assert len(kept) == len(lines) - 1
    bad = tmp_path / "bad.dbc"
    bad.write_text("\n".join(kept) + "\n")
    line = next(i + 1 for i, ln in enumerate(kept) if ln.startswith("VAL_ 257 series_sub"))
    with pytest.raises(DbcError, match=rf"line {line}: VAL_ 257 series_sub\): the signal was removed or renamed; "
                                       "delete its VAL_ line, or restore the signal"):
        load_dbc(bad)
