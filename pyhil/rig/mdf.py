"""trace.mf4: a run's trace as ASAM MDF 4 (`pyhil run --trace-format mf4`), for the tools
calibration engineers open measurements in (CANape, MDA, asammdf's GUI).

The same channels as trace.csv (pyhil.rig.trace), on one time master `t_s`: physical
values with their units, the energy and work modes as integers with a value-to-text
conversion (EV/CD/CS, SAFE/PURE_ELECTRIC/...), so a tool shows the names and can still
plot the numbers, and the engine BSFC as NaN where the engine delivers no torque.
Written from trace.csv once the run has ended (an interrupted run's partial trace too).
"""

from __future__ import annotations

import datetime
from enum import IntEnum
from pathlib import Path

import numpy as np

from pyhil.controller.types import EnergyMode, WorkMode
from pyhil.errors import UserError
from pyhil.rig.trace import TRACE_FIELDS, read_trace

# The unit of each channel, from the name's suffix (the project's naming rule).
UNITS = {
    "t_s": "s", "v_ref_kmh": "km/h", "v_kmh": "km/h", "soc_pct": "%", "clutch": "", "eng_spd_rpm": "rpm",
    "eng_trq_Nm": "Nm", "isg_trq_Nm": "Nm", "tm_spd_rpm": "rpm", "tm_trq_Nm": "Nm", "brake_friction_Nm": "Nm",
    "batt_power_kW": "kW", "fuel_L_cum": "L", "elec_kWh_cum": "kWh", "p_demand_kW": "kW", "p_out_kW": "kW",
    "acc_pedal": "1", "eng_bsfc_g_per_kWh": "g/kWh", "fault_flags": "",
}
ENUMS: dict[str, type[IntEnum]] = {"energy_mode": EnergyMode, "work_mode": WorkMode}
INTEGERS = ("clutch", "fault_flags")


class MdfError(UserError):
    """MDF output not possible (asammdf missing); the message says what to install."""


def value_to_text(enum: type[IntEnum]) -> dict[str, object]:
    """asammdf's conversion dictionary for a value-to-text table (MDF4 CC type TABX)."""
    conv: dict[str, object] = {}
    for i, member in enumerate(enum):
        conv[f"val_{i}"] = int(member)
        conv[f"text_{i}"] = member.name
    conv["default_addr"] = "?"
    return conv


def write_mdf(trace_csv: Path, out: Path, comment: str = "", start: datetime.datetime | None = None) -> Path:
    """trace.csv -> MDF 4.10 at `out`; returns `out`. `start`: when the run began (the
    measurement's start time in the file; else asammdf puts the time of writing)."""
    try:
        from asammdf import MDF, Signal
    except ImportError:
        raise MdfError("--trace-format mf4 needs asammdf: pip install 'pyhil[mdf]' "
                       "(make setup installs it)") from None
    cols = read_trace(trace_csv)
    t = cols["t_s"]
    signals = []
    for name in TRACE_FIELDS[1:]:
        if name in ENUMS:
            enum = ENUMS[name]
            codes = {m.name: int(m) for m in enum}
            samples = np.array([codes.get(str(v), -1) for v in cols[name]], dtype=np.int8)
            signals.append(Signal(samples, t, name=name, conversion=value_to_text(enum),
                                  comment=f"{enum.__name__}: " + ", ".join(f"{int(m)} {m.name}" for m in enum)))
        elif name in INTEGERS:
            signals.append(Signal(cols[name].astype(np.uint32), t, name=name, unit=UNITS[name]))
        else:
            signals.append(Signal(cols[name], t, name=name, unit=UNITS[name]))
    mdf = MDF(version="4.10")
    if start is not None:
        mdf.header.start_time = start
    mdf.append(signals, comment=comment or "pyhil run", common_timebase=True)
    mdf.header.comment = comment or "pyhil run"
    mdf.save(out, overwrite=True)
    mdf.close()
    return out


__all__ = ["UNITS", "MdfError", "value_to_text", "write_mdf"]
