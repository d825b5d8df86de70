"""A scripted drive through every energy mode and work mode, printing the decisions.

No plant model here: speed ramps to each phase's target and SoC is scripted, so each
phase lands the controller in one rule of the paper. It ends with the modes visited and
fails (exit 1) if one of Table 2's work modes was never reached.
"""

from __future__ import annotations

import csv
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from pyhil.controller import EnergyMode, Inputs, Outputs, SeriesSub, Vcu, WorkMode, raw_fields
from pyhil.plant.params import Vehicle

STEP_S = 0.01


@dataclass(frozen=True)
class Phase:
    name: str
    duration_s: float
    soc_pct: tuple[float, float]  # start, end (linear)
    v_kmh: tuple[float, float]
    acc_pct: float = 0.0
    brk_pct: float = 0.0
    charge_event: bool = False


PHASES = (
    Phase("Key on, accelerator released (the safety layer waits for it)", 0.1, (75, 75), (0, 0)),
    Phase("EV: pull away", 3.0, (75, 74), (0, 30), acc_pct=40),
    Phase("EV: brake (no regen in EV)", 2.0, (74, 74), (30, 12), brk_pct=15),
    Phase("SoC falls through 65 %", 3.0, (66, 64), (12, 25), acc_pct=20),
    Phase("CD high speed, demand in area", 3.0, (60, 60), (45, 50), acc_pct=30),
    Phase("CD high speed, demand above area", 2.0, (60, 59.9), (50, 55), acc_pct=80),
    Phase("CD high speed, light demand", 2.0, (59.9, 59.9), (55, 55), acc_pct=8),
    Phase("CD brake, clutch kept closed", 2.0, (59.9, 60), (55, 30), brk_pct=12),
    Phase("CD brake, low speed", 2.0, (60, 60.1), (19, 8), brk_pct=12),
    Phase("SoC falls below 30 %: series", 3.0, (30.2, 29.5), (10, 20), acc_pct=20),
    Phase("CS 30-31 %: APU follows demand", 3.0, (30.5, 30.5), (20, 25), acc_pct=30),
    Phase("CS: demand above APU maximum", 2.0, (30.5, 30.4), (25, 30), acc_pct=100),
    Phase("CS 29-30 %, high speed: charge", 3.0, (29.5, 29.5), (45, 50), acc_pct=20),
    Phase("CS 30-31 %, high speed", 2.0, (30.6, 30.6), (50, 50), acc_pct=30),
    Phase("SoC rises above 31 %: back to CD", 2.0, (30.9, 31.2), (50, 50), acc_pct=30),
    Phase("Stop, plug-in charge: EV again", 2.0, (90, 90), (0, 0), charge_event=True),
)

TABLE2 = {
    WorkMode.PURE_ELECTRIC, WorkMode.REGEN_LOW, WorkMode.SERIES, WorkMode.REGEN_HIGH,
    WorkMode.ENGINE_DIRECT, WorkMode.ENGINE_DIRECT_CHARGE, WorkMode.PARALLEL,
}


def script(phases: tuple[Phase, ...] = PHASES, vehicle: Vehicle | None = None) -> Iterator[tuple[Phase, Inputs]]:
    vehicle = vehicle or Vehicle()
    for ph in phases:
        n = round(ph.duration_s / STEP_S)
        for k in range(n):
            f = k / max(n - 1, 1)
            v = ph.v_kmh[0] + (ph.v_kmh[1] - ph.v_kmh[0]) * f
            yield ph, Inputs(
                soc_pct=ph.soc_pct[0] + (ph.soc_pct[1] - ph.soc_pct[0]) * f,
                veh_spd_kmh=v,
                tm_spd_rpm=vehicle.shaft_rpm_from_kmh(v),
                acc_pedal_pct=ph.acc_pct,
                brk_pedal_pct=ph.brk_pct,
                charge_event=ph.charge_event and k < 5,
                p_dis_max_kW=150.0,
                p_chg_max_kW=100.0,
            )


def describe(o: Outputs) -> str:
    sub = f"/{o.series_sub.name}" if o.series_sub != SeriesSub.NONE else ""
    return (
        f"{o.energy_mode.name:2s} {o.work_mode.name + sub:24s} clutch={'closed' if o.clutch_closed else 'open  '} "
        f"Te={o.eng_trq_Nm:6.1f} Tisg={o.isg_trq_Nm:7.1f} Tm={o.tm_trq_Nm:7.1f} "
        f"brake={o.brk_fric_wheel_Nm:6.0f} Nm(wheel)"
    )


def run(record: Path | None = None, outputs: Path | None = None, echo=print) -> int:
    vcu = Vcu()
    seen: set[WorkMode] = set()
    energy_seen: set[EnergyMode] = set()
    in_rows: list[dict[str, int]] = []
    out_rows: list[dict[str, int]] = []
    prev: Outputs | None = None
    current: Phase | None = None
    last: Outputs | None = None
    last_v = 0.0
    t = 0.0
    echo(f"{'t [s]':>6}  {'SoC %':>5} {'v km/h':>6}  decision")
    for ph, inp in script():
        if ph is not current:
            if current is not None and last is not None:
                echo(f"{t:6.2f}  {last.soc_used_pct:5.1f} {last_v:6.1f}  {describe(last)}")
            echo(f"-- {ph.name}")
            current = ph
        # Ideal actuators and engine speed sensor (Vcu.step fills them in).
        o = vcu.step(inp)
        if record:
            in_rows.append(raw_fields(vcu.last_raw_inputs()))
        if outputs:
            out_rows.append(raw_fields(vcu.last_raw_outputs()))
        if prev is not None and o.energy_mode != prev.energy_mode:
            echo(f"{t:6.2f}  energy mode {prev.energy_mode.name} -> {o.energy_mode.name} at SoC {o.soc_used_pct:.2f} %")
        seen.add(o.work_mode)
        energy_seen.add(o.energy_mode)
        prev, last, last_v = o, o, inp.veh_spd_kmh
        t += STEP_S
    if last is not None:
        echo(f"{t:6.2f}  {last.soc_used_pct:5.1f} {last_v:6.1f}  {describe(last)}")
    for path, rows in ((record, in_rows), (outputs, out_rows)):
        if path and rows:
            with path.open("w", newline="") as fh:
                w = csv.DictWriter(fh, fieldnames=list(rows[0]))
                w.writeheader()
                w.writerows(rows)
    missing = sorted(m.name for m in TABLE2 - seen)
    echo(f"\nwork modes visited: {', '.join(sorted(m.name for m in seen))}")
    echo(f"energy modes visited: {', '.join(sorted(m.name for m in energy_seen))}")
    if missing:
        echo(f"NOT visited: {', '.join(missing)}")
        return 1
    echo("all seven work modes of Table 2 and all three energy modes reached")
    return 0
