"""The MCU path: golden-vector comparison, missing tools, float helpers in the image.
(`make mcu-test`, part of `make test`, runs the full 131,301-step comparison.)"""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from pyhil.tools import golden

ROOT = Path(__file__).resolve().parent.parent
CHECK = ROOT / "firmware" / "tools" / "check_core.py"


def write_outputs(path: Path, rows: list[tuple]) -> None:
    path.write_bytes(b"".join(golden.OUT_FMT.pack(*r) for r in rows))


def test_compare_reports_first_differing_step(tmp_path):
    base = [(k % 100, 0, 50, 0, 0, 1, 1, 1, 5, 0, 0, 5000, -17, 20) for k in range(500)]
    changed = list(base)
    changed[321] = (*base[321][:4], 99, *base[321][5:])
    write_outputs(tmp_path / "a.bin", base)
    write_outputs(tmp_path / "b.bin", changed)
    r = golden.compare(tmp_path / "a.bin", tmp_path / "b.bin", 40.0)
    assert r["first_diff"]["step"] == 321
    assert r["first_diff"]["fields"] == ["brk_fric_daNm: host 0 target 99"]
    write_outputs(tmp_path / "c.bin", base)
    same = golden.compare(tmp_path / "a.bin", tmp_path / "c.bin", 40.0)
    assert same["first_diff"] is None and same["steps"] == 500
    assert same["instr_mean"] == 800.0, "cycle column x instructions per tick"


def test_missing_qemu_names_the_package(tmp_path, monkeypatch):
    monkeypatch.setattr(shutil, "which", lambda _: None)
    with pytest.raises(golden.GoldenError, match="apt-get install qemu-system-arm"):
        golden.run_mcu(tmp_path)


def test_image_has_no_float_helpers():
    assert golden.mcu_image().is_file(), "make cross builds it"
    r = subprocess.run([sys.executable, str(CHECK), "--nm", "arm-none-eabi-nm", "--image", str(golden.mcu_image())],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr


def test_image_check_catches_linked_float(tmp_path):
    (tmp_path / "f.c").write_text("double g(double x); double g(double x) { return x * 1.5 + 2.0; }\n"
                                  "void _start(void); void _start(void) { (void)g(3.0); for (;;) {} }\n")
    subprocess.run(["arm-none-eabi-gcc", "-mcpu=cortex-m4", "-mthumb", "-mfloat-abi=soft", "-O1", "-nostdlib",
                    "f.c", "-lgcc", "-o", "f.elf"], cwd=tmp_path, check=True)
    r = subprocess.run([sys.executable, str(CHECK), "--nm", "arm-none-eabi-nm", "--image", str(tmp_path / "f.elf")],
                       capture_output=True, text=True)
    assert r.returncode == 1 and "__aeabi_d" in r.stderr
