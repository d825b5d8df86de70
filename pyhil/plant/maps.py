"""Component maps read from pyhil/plant/data, scaled to the paper's bus.

This is the one place that reads the data files, and the maps' one interpolation
(pyhil.plant.interp: piecewise-linear curves, bilinear maps, clamped to their axes):
the plant models, the controller design (pyhil.design) and through it the firmware
table generator (pyhil.codegen.tables) all evaluate the maps here, so the controller's
tables and the simulated components can never disagree about the source data, its
scaling or how it is read between its points.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np

from pyhil.errors import UserError
from pyhil.plant.interp import Lut1, Lut2
from pyhil.plant.params import Params
from pyhil.resources import data_dir

DATA_DIR = data_dir()  # package data (pyhil.resources)


class DataFileError(UserError):
    """A data file is missing or malformed; the message names the file and line."""


LINE = "#line"  # read_csv_columns: the key of the rows' line numbers


def read_csv_columns(
    path: Path, columns: tuple[str, ...], optional: tuple[str, ...] = ()
) -> dict[str, np.ndarray]:
    """Read named numeric columns; empty cells in `optional` columns become NaN. The
    key LINE holds each row's line number in the file (blank lines are skipped, so a
    row's index is not its line), for messages about a row."""
    if path.is_dir():
        raise DataFileError(f"{path}: a folder, not a CSV file")
    if not path.is_file():
        raise DataFileError(f"{path}: file not found")
    try:
        with path.open(newline="", encoding="utf-8-sig") as fh:  # a BOM (spreadsheet exports) is skipped
            # skipinitialspace: "time_s, speed_kmh" (a space after each comma) reads as meant
            reader = csv.DictReader(fh, skipinitialspace=True)
            header = reader.fieldnames or []
            missing = [c for c in columns + optional if c not in header]
            if missing:
                hint = ""
                if len(header) == 1 and ";" in header[0]:
                    hint = " (the header is one field with semicolons: save the CSV comma-separated)"
                raise DataFileError(f"{path}:1: missing column(s) {', '.join(missing)}{hint}")
            out: dict[str, list[float]] = {c: [] for c in columns + optional}
            lines: list[int] = []
            for row in reader:
                line = reader.line_num
                if None in row:  # more fields than the header: a shifted row, e.g. "1,5" for 1.5
                    n = len(header) + len(row[None])  # type: ignore[index]
                    raise DataFileError(
                        f"{path}:{line}: {n} fields, the header has {len(header)} "
                        "(decimal commas? use a point: 1.5)"
                    )
                for c in columns + optional:
                    text = (row.get(c) or "").strip()
                    if text == "" and c in optional:
                        out[c].append(math.nan)
                        continue
                    if text == "":
                        raise DataFileError(f"{path}:{line}: column {c!r}: empty cell")
                    try:
                        value = float(text)
                    except ValueError:
                        raise DataFileError(
                            f"{path}:{line}: column {c!r}: not a number: {text!r}"
                        ) from None
                    if not math.isfinite(value):
                        raise DataFileError(f"{path}:{line}: column {c!r}: not finite")
                    out[c].append(value)
                lines.append(line)
    except UnicodeDecodeError as exc:
        raise DataFileError(f"{path}: not a text CSV file ({exc.reason})") from None
    if not out[columns[0]]:
        raise DataFileError(f"{path}: no data rows")
    result = {c: np.asarray(v, dtype=float) for c, v in out.items()}
    result[LINE] = np.asarray(lines, dtype=np.int64)
    return result


def _require_increasing(path: Path, name: str, cols: dict[str, np.ndarray]) -> None:
    bad = np.nonzero(np.diff(cols[name]) <= 0)[0]
    if bad.size:  # the row that breaks the order
        raise DataFileError(
            f"{path}:{int(cols[LINE][bad[0] + 1])}: column {name!r} must increase strictly"
        )


def _grid(path: Path, x: np.ndarray, y: np.ndarray, z: np.ndarray, names: tuple[str, str]):
    """Turn long-format (x, y, z) rows into axes and a full 2-D table z[ix, iy]."""
    xs, ys = np.unique(x), np.unique(y)
    table = np.full((xs.size, ys.size), np.nan)
    ix, iy = np.searchsorted(xs, x), np.searchsorted(ys, y)
    table[ix, iy] = z
    if np.isnan(table).any():
        i, j = np.argwhere(np.isnan(table))[0]
        raise DataFileError(
            f"{path}: map is not a full grid: no row for {names[0]}={xs[i]:g}, "
            f"{names[1]}={ys[j]:g}"
        )
    return xs, ys, table


@dataclass(frozen=True)
class EngineMap:
    """Diesel engine, scaled to the paper's 147 kW (torque axis scaled)."""

    speed_rpm: np.ndarray  # BSFC map speed axis
    torque_Nm: np.ndarray  # BSFC map torque axis
    bsfc_g_per_kWh: np.ndarray  # [speed, torque]
    full_load_speed_rpm: np.ndarray
    full_load_torque_Nm: np.ndarray

    @cached_property
    def bsfc(self) -> Lut2:
        """BSFC [g/kWh] at (speed, torque): bilinear, clamped to the map's axes."""
        return Lut2(self.speed_rpm, self.torque_Nm, self.bsfc_g_per_kWh)

    @cached_property
    def _full_load(self) -> Lut1:
        return Lut1(self.full_load_speed_rpm, self.full_load_torque_Nm)

    def full_load(self, n_rpm: float) -> float:
        """Full-load torque; none outside the curve's speeds (the engine does not run)."""
        if n_rpm < self.full_load_speed_rpm[0] or n_rpm > self.full_load_speed_rpm[-1]:
            return 0.0
        return self._full_load(n_rpm)


def load_engine(params: Params, data_dir: Path = DATA_DIR) -> EngineMap:
    k = params.scaling.engine_torque_scale
    p_map = data_dir / "engine_advisor_FC_CI205_ddc_s50_bsfc_map.csv"
    m = read_csv_columns(p_map, ("engine_speed_rpm", "torque_Nm", "bsfc_g_per_kWh"))
    if (m["bsfc_g_per_kWh"] <= 0).any():
        raise DataFileError(f"{p_map}: bsfc_g_per_kWh must be positive")
    xs, ys, table = _grid(
        p_map, m["engine_speed_rpm"], m["torque_Nm"], m["bsfc_g_per_kWh"], ("speed", "torque")
    )
    p_fl = data_dir / "engine_advisor_FC_CI205_ddc_s50_max_torque.csv"
    fl = read_csv_columns(p_fl, ("engine_speed_rpm", "max_torque_Nm_derived"))
    _require_increasing(p_fl, "engine_speed_rpm", fl)
    return EngineMap(xs, ys * k, table, fl["engine_speed_rpm"], fl["max_torque_Nm_derived"] * k)


@dataclass(frozen=True)
class MotorMap:
    """A PM machine scaled in speed and torque; efficiency mirrored for generating."""

    name: str
    speed_rpm: np.ndarray
    torque_Nm: np.ndarray
    efficiency: np.ndarray  # [speed, torque], motoring quadrant
    max_speed_rpm: np.ndarray
    max_torque_Nm: np.ndarray
    rated_kW: float

    @cached_property
    def eta(self) -> Lut2:
        """Efficiency at (|speed|, |torque|): bilinear, clamped to the map's axes."""
        return Lut2(self.speed_rpm, self.torque_Nm, self.efficiency)

    @cached_property
    def _max_torque(self) -> Lut1:
        return Lut1(self.max_speed_rpm, self.max_torque_Nm)

    def efficiency_at(self, n_rpm: float, t_Nm: float) -> float:
        """Efficiency in either quadrant (the motoring map mirrored about T = 0)."""
        return self.eta(abs(n_rpm), abs(t_Nm))

    def max_torque(self, n_rpm: float) -> float:
        """Peak torque at |speed|; none above the top speed."""
        n = abs(n_rpm)
        if n > self.max_speed_rpm[-1]:
            return 0.0
        return self._max_torque(n)


def load_motor(which: str, params: Params, data_dir: Path = DATA_DIR) -> MotorMap:
    """`which` is "tm" (drive motor, UQM PM100) or "isg" (PM58)."""
    s = params.scaling
    if which == "tm":
        eff_file, lim_file = "motor_advisor_MC_PM100_UQM_efficiency_map.csv", (
            "motor_advisor_MC_PM100_UQM_torque_limits.csv"
        )
        lim_col, ks, kt, rated = "peak_torque_Nm", s.tm_speed_scale, s.tm_torque_scale, s.tm_rated_kW
    elif which == "isg":
        eff_file, lim_file = "motor_advisor_MC_PM58_efficiency_map.csv", (
            "motor_advisor_MC_PM58_max_torque.csv"
        )
        lim_col, ks, kt, rated = "max_torque_Nm", s.isg_speed_scale, s.isg_torque_scale, s.isg_rated_kW
    else:
        raise ValueError(f"unknown motor {which!r}")
    p_eff = data_dir / eff_file
    e = read_csv_columns(p_eff, ("speed_rpm", "torque_Nm", "efficiency_fraction"))
    if ((e["efficiency_fraction"] <= 0) | (e["efficiency_fraction"] > 1)).any():
        raise DataFileError(f"{p_eff}: efficiency_fraction must be in (0, 1]")
    xs, ys, table = _grid(p_eff, e["speed_rpm"], e["torque_Nm"], e["efficiency_fraction"], ("speed", "torque"))
    p_lim = data_dir / lim_file
    lim = read_csv_columns(p_lim, ("speed_rpm", lim_col))
    _require_increasing(p_lim, "speed_rpm", lim)
    return MotorMap(which, xs * ks, ys * kt, table, lim["speed_rpm"] * ks, lim[lim_col] * kt, rated)


@dataclass(frozen=True)
class CellData:
    """A123 LFP cell: OCV and 1-s pulse resistance versus SoC (fraction)."""

    ocv_soc: np.ndarray
    ocv_V: np.ndarray
    r_soc: np.ndarray
    r_dis_ohm: np.ndarray
    r_chg_ohm: np.ndarray
    capacity_Ah: float = 2.0726  # measured at C/30 (SOURCES.md)


def load_cell(data_dir: Path = DATA_DIR) -> CellData:
    p_ocv = data_dir / "battery_lfp_a123_26650_ocv_25C.csv"
    o = read_csv_columns(p_ocv, ("soc_fraction", "ocv_estimate_V"))
    _require_increasing(p_ocv, "soc_fraction", o)
    p_r = data_dir / "battery_lfp_a123_26650_resistance_1s_25C.csv"
    r = read_csv_columns(
        p_r, ("soc_center",), optional=("r_discharge_1s_median_ohm", "r_charge_1s_median_ohm")
    )
    ok = ~(np.isnan(r["r_discharge_1s_median_ohm"]) | np.isnan(r["r_charge_1s_median_ohm"]))
    if ok.sum() < 2:
        raise DataFileError(f"{p_r}: fewer than two SoC bins with both resistances")
    return CellData(
        o["soc_fraction"], o["ocv_estimate_V"], r["soc_center"][ok],
        r["r_discharge_1s_median_ohm"][ok], r["r_charge_1s_median_ohm"][ok],
    )
