"""trace.csv: one row per trace period, the state of the run at that instant.

Written as the run goes (`TraceWriter`: a row is on disk once written, so an
interrupted run leaves a valid partial file) and read back for reports and comparisons
(`read_trace`). UTF-8, LF line ends, a header row of TRACE_FIELDS. The first row is the
initial state at t = 0 s, before the first 10 ms step; the row at t holds the state
at t: speeds, SoC, the plant's torques and the energies used so far, and the
controller's modes and the driver's pedal of the step that led there. `energy_mode`
and `work_mode` are names (EV, CD, CS; SAFE, PURE_ELECTRIC, ...), `fault_flags` an
integer, an engine BSFC only while the engine delivers torque (else empty).
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from pyhil.errors import UserError

TRACE_FIELDS = (
    "t_s", "v_ref_kmh", "v_kmh", "soc_pct", "energy_mode", "work_mode", "clutch", "eng_spd_rpm",
    "eng_trq_Nm", "isg_trq_Nm", "tm_spd_rpm", "tm_trq_Nm", "brake_friction_Nm", "batt_power_kW",
    "fuel_L_cum", "elec_kWh_cum", "p_demand_kW", "p_out_kW", "acc_pedal", "eng_bsfc_g_per_kWh",
    "fault_flags",
)
NAME_FIELDS = ("energy_mode", "work_mode")  # read back as names (numpy str arrays)


class TraceError(UserError):
    """A trace file is missing or unreadable; the message names it."""


class TraceWriter:
    """Rows written as they come, so an interrupted run leaves a valid partial file."""

    def __init__(self, path: Path) -> None:
        self._fh = path.open("w", newline="", encoding="utf-8")
        self._w = csv.writer(self._fh, lineterminator="\n")
        self._w.writerow(TRACE_FIELDS)

    def row(self, values: tuple) -> None:
        self._w.writerow(values)

    def close(self) -> None:
        self._fh.close()


def read_trace(path: Path) -> dict[str, np.ndarray]:
    """Every column: floats (NaN where empty), the mode columns as names."""
    if not path.is_file():
        if path.parent.is_file():
            raise TraceError(f"{path.parent}: a file, not a run folder (give the --out folder of a `pyhil run`)")
        raise TraceError(f"{path}: no trace (write one with `pyhil run`)")
    try:
        with path.open(newline="", encoding="utf-8-sig") as fh:
            rows = list(csv.DictReader(fh))
    except UnicodeDecodeError as exc:
        raise TraceError(f"{path}: not a text CSV file ({exc.reason})") from None
    if not rows:
        raise TraceError(f"{path}: empty trace")
    missing = [k for k in TRACE_FIELDS if k not in rows[0]]
    if missing:
        raise TraceError(f"{path}: not a pyhil trace (missing column(s) {', '.join(missing)})")
    out: dict[str, np.ndarray] = {}
    for key in rows[0]:
        if key in NAME_FIELDS:
            out[key] = np.array([r[key] for r in rows])
            continue
        try:
            out[key] = np.array([float(r[key]) if r[key] != "" else np.nan for r in rows])
        except (TypeError, ValueError):
            raise TraceError(f"{path}: column {key!r} holds a value that is not a number") from None
    return out


__all__ = ["NAME_FIELDS", "TRACE_FIELDS", "TraceError", "TraceWriter", "read_trace"]
