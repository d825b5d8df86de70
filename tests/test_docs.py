"""Docs stay true: every calibration entry documented, every C field mirrored."""

from __future__ import annotations

import re
from pathlib import Path

from pyhil.controller import calib_field_names

ROOT = Path(__file__).resolve().parent.parent


def c_calib_fields() -> list[str]:
    text = (ROOT / "firmware/vcu_c/core/vcu_calib.h").read_text()
    body = text[text.index("typedef struct {"):text.index("} vcu_calib_t;")]
    return re.findall(r"^\s+\w+_t\s+(\w+);", body, re.M)


def test_binding_mirrors_calib_struct_in_order():
    assert calib_field_names() == c_calib_fields()


def test_every_calibration_entry_documented():
    doc = (ROOT / "docs/calibration.md").read_text()
    missing = [f for f in c_calib_fields() if f"`{f}`" not in doc]
    assert not missing


def test_make_help_lists_every_target():
    mk = (ROOT / "Makefile").read_text()
    phony = re.search(r"^\.PHONY:(.*)$", mk, re.M).group(1).split()
    documented = re.findall(r"^([a-z-]+):.*## ", mk, re.M)
    assert sorted(phony) == sorted(documented)
