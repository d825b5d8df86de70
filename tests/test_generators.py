"""Generated firmware files are current; bad inputs to the generators stop them with a
message naming the file (and line)."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from pyhil.can.dbc import DEFAULT_DBC, DbcError, load_dbc
from pyhil.codegen import dbc_c, tables
from pyhil.plant.maps import DATA_DIR

ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.parametrize("gen", [dbc_c, tables], ids=["codec", "tables"])
def test_generated_files_are_current(gen):
    assert gen.main(["--check"]) == 0, "run `make gen` and commit the result"


def test_stale_file_is_detected(tmp_path, caplog):
    params = tables.Params()
    files = tables.render(tables.build_tables(params), params, root=tmp_path)
    files = {tmp_path / p.name: text for p, text in files.items()}
    for p, text in files.items():
        p.write_text(text.replace("1200", "1201"))
    from pyhil.codegen.common import write_or_check

    assert write_or_check(files, check=True) == 1
    assert "stale" in caplog.text


def corrupt_copy(tmp_path: Path, name: str, line_no: int, new_line: str) -> Path:
    data = tmp_path / "data"
    shutil.copytree(DATA_DIR, data)
    lines = (data / name).read_text().splitlines()
    lines[line_no - 1] = new_line
    (data / name).write_text("\n".join(lines) + "\n")
    return data


def run_tables(data: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "pyhil.codegen.tables", "--check", "--data-dir", str(data)],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )


def test_bad_number_names_file_and_line(tmp_path):
    f = "engine_advisor_FC_CI205_ddc_s50_bsfc_map.csv"
    r = run_tables(corrupt_copy(tmp_path, f, 7, "1200,738.132,abc,1.0"))
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert f"{f}:7:" in r.stderr and "bsfc_g_per_kWh" in r.stderr


def test_unordered_curve_names_file_and_line(tmp_path):
    f = "motor_advisor_MC_PM58_max_torque.csv"
    r = run_tables(corrupt_copy(tmp_path, f, 4, "100,402,21.05"))
    assert r.returncode == 2 and f"{f}:4:" in r.stderr


def test_missing_column_and_file(tmp_path):
    f = "motor_advisor_MC_PM100_UQM_torque_limits.csv"
    r = run_tables(corrupt_copy(tmp_path, f, 1, "speed_rpm,peak,continuous_torque_Nm"))
    assert r.returncode == 2 and f"{f}:1: missing column" in r.stderr
    (tmp_path / "data" / f).unlink()
    r = run_tables(tmp_path / "data")
    assert r.returncode == 2 and "file not found" in r.stderr


def test_dbc_loads_and_rejects_bad_files(tmp_path):
    load_dbc(DEFAULT_DBC)
    bad = tmp_path / "bad.dbc"
    bad.write_text(DEFAULT_DBC.read_text().replace("sync_seq : 0|16@1+", "sync_seq : 7|16@0+"))
    with pytest.raises(DbcError, match="little-endian"):
        load_dbc(bad)
    bad.write_text('VERSION ""\nBO_ one X 8 Y @@@\n')
    with pytest.raises(DbcError, match=r"bad\.dbc: cannot parse"):
        load_dbc(bad)
    r = subprocess.run(
        [sys.executable, "-m", "pyhil.codegen.dbc_c", "--check", "--dbc", str(bad)],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert r.returncode == 2 and "Traceback" not in r.stderr and "bad.dbc" in r.stderr


def _without(text: str, line_part: str) -> str:
    kept = [ln for ln in text.splitlines() if line_part not in ln]
    assert len(kept) < len(text.splitlines()), line_part
    return "\n".join(kept) + "\n"


@pytest.mark.parametrize(
    ("edit", "expected"),
    [
        (lambda t: _without(t, "SG_ brk_pedal_pml"), "DRV_Pedal: signal brk_pedal_pml missing"),
        (lambda t: t.replace("BO_ 769 VCU_Diag", "BO_ 769 VCU_Diagnostics"), "message VCU_Diag missing"),
        (
            lambda t: t.replace("BO_ 256 ", "BO_ 258 "),
            "VCU_PtCmd: the rig expects identifier 0x100, not 0x102",
        ),
        (lambda t: t.replace("BO_ 561 ", "BO_ 560 "), "share identifier 0x230"),
    ],
    ids=["signal", "message", "rig-id", "duplicate-id"],
)
def test_a_dbc_without_what_the_code_uses_is_refused_before_any_c_is_written(tmp_path, edit, expected):
    """A DBC that lacks a message or signal the core and the rig use, or moves an
    identifier the rig listens for, stops `make gen` and `pyhil` with the name, before
    `make gen` writes C that would not compile (REQUIRED in pyhil/can/dbc.py)."""
    bad = tmp_path / "edited.dbc"
    bad.write_text(edit(DEFAULT_DBC.read_text()))
    with pytest.raises(DbcError, match=expected):
        load_dbc(bad)
    gen = {p: p.read_bytes() for p in (ROOT / dbc_c.GEN_DIR).iterdir()}
    r = subprocess.run(
        [sys.executable, "-m", "pyhil.codegen.dbc_c", "--dbc", str(bad)],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert r.returncode == 2 and "Traceback" not in r.stderr and expected.split(":")[0] in r.stderr
    assert {p: p.read_bytes() for p in (ROOT / dbc_c.GEN_DIR).iterdir()} == gen
    r = subprocess.run(
        [sys.executable, "-m", "pyhil", "busload", "--dbc", str(bad)],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert r.returncode != 0 and "Traceback" not in r.stderr and "edited.dbc" in r.stderr


def test_removing_the_e2e_fields_of_a_protected_frame_is_refused(tmp_path):
    text = DEFAULT_DBC.read_text()
    start = text.index("BO_ 272 DRV_Pedal")
    end = text.index("\n\n", start)
    block = "\n".join(
        ln for ln in text[start:end].splitlines() if "alive_counter" not in ln and "checksum" not in ln
    )
    bad = tmp_path / "edited.dbc"
    bad.write_text(text[:start] + block + text[end:])
    with pytest.raises(DbcError, match="DRV_Pedal: must keep its alive_counter and checksum"):
        load_dbc(bad)
