"""The safety envelope of docs/calibration.md is the one vcu_calib_check enforces: each
bound the table states is accepted at its edge and refused one step beyond, with the
message naming the field, and every entry of the safety layer has a bound."""

from __future__ import annotations

import ctypes as C
import re
from pathlib import Path

import pytest

from pyhil.controller import VCU_ERR_CALIB, Vcu

DOC = (Path(__file__).resolve().parent.parent / "docs/calibration.md").read_text()


def section(title: str) -> str:
    start = DOC.index(title)
    end = DOC.find("\n## ", start + 1)
    return DOC[start:end if end > 0 else len(DOC)]


def table_rows(text: str) -> list[list[str]]:
    rows = [[c.strip() for c in line.strip().strip("|").split("|")] for line in text.splitlines()
            if line.startswith("| `")]
    return rows


def bounds(cell: str) -> list[tuple[str, int]]:
    """("max", N) for "<= N", ("min", N) for ">= N", both for "A to B"."""
    m = re.match(r"(\d+) to (\d+)", cell)
    if m:
        return [("min", int(m[1])), ("max", int(m[2]))]
    m = re.match(r"(<=|>=) (\d+)", cell)
    assert m, f"envelope cell not understood: {cell!r}"
    return [("max" if m[1] == "<=" else "min", int(m[2]))]


ENVELOPE = [(row[0].strip("`"), kind, value) for row in table_rows(section("## Safety envelope"))
            for kind, value in bounds(row[1])]


def test_the_envelope_table_is_there_and_covers_the_safety_layer():
    fields = {f for f, _, _ in ENVELOPE}
    assert len(fields) >= 20
    safety_layer = DOC[DOC.index("Safety layer (docs/safety.md):"):DOC.index("## Safety envelope")]
    layer_entries = {row[0].strip("`") for row in table_rows(safety_layer)}
    assert layer_entries and layer_entries <= fields, f"without a bound: {sorted(layer_entries - fields)}"


@pytest.mark.parametrize(("field", "kind", "value"), ENVELOPE, ids=[f"{f}-{k}" for f, k, _ in ENVELOPE])
def test_each_documented_bound_is_the_checks_edge(lib, field, kind, value):
    cal = Vcu.default_calib(lib)
    setattr(cal, field, value)
    assert lib.vcu_calib_problem(C.byref(cal)) == b"", f"{field} = {value}, the documented edge, passes"
    setattr(cal, field, value + 1 if kind == "max" else value - 1)
    assert lib.vcu_calib_check(C.byref(cal)) == VCU_ERR_CALIB
    problem = lib.vcu_calib_problem(C.byref(cal)).decode()
    assert field in problem and len(problem) <= 50, problem
