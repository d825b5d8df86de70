"""Plots and a Markdown report of a run (what the paper's Figs. 14-20 and 22 show)."""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from pyhil.design import optimal_area
from pyhil.errors import UserError
from pyhil.plant.maps import load_engine
from pyhil.plant.params import Params
from pyhil.report.faults import markdown as fault_markdown
from pyhil.rig.trace import read_trace

MODE_LEVEL = {"EV": 1, "CS": 2, "CD": 3}  # the paper's Fig. 18 numbering
# Summary entries with sections of their own rather than a table row.
STRUCTURED = {"mode_switches", "safety_violations_by_rule", "safety_first_violations", "fault_verdicts",
              "controller_lost", "files"}


def _save(fig, path: Path) -> str:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path.name


def make_plots(out_dir: Path, tr: dict[str, np.ndarray], bus: dict | None) -> list[tuple[str, str]]:
    t = tr["t_s"]
    figs: list[tuple[str, str]] = []

    fig, ax = plt.subplots(figsize=(10, 3.2))
    ax.plot(t, tr["v_ref_kmh"], lw=0.8, label="cycle")
    ax.plot(t, tr["v_kmh"], lw=0.8, ls="--", label="bus")
    ax.set(xlabel="t [s]", ylabel="v [km/h]", title="Velocity following (Fig. 14)")
    ax.legend()
    figs.append(("Velocity following", _save(fig, out_dir / "velocity.png")))

    fig, ax = plt.subplots(figsize=(10, 3.2))
    ax.plot(t, tr["p_demand_kW"], lw=0.7, label="demand")
    ax.plot(t, tr["p_out_kW"], lw=0.7, alpha=0.8, label="powertrain output")
    ax.set(xlabel="t [s]", ylabel="P [kW]", title="Power following (Fig. 15)")
    ax.legend()
    figs.append(("Power following", _save(fig, out_dir / "power.png")))

    fig, ax = plt.subplots(figsize=(10, 3.5))
    ax.plot(t, tr["eng_trq_Nm"], lw=0.7, label="engine")
    ax.plot(t, tr["isg_trq_Nm"], lw=0.7, label="ISG")
    ax.plot(t, tr["tm_trq_Nm"], lw=0.7, alpha=0.8, label="drive motor")
    ax.set(xlabel="t [s]", ylabel="T [Nm]", title="Component torques (Fig. 16)")
    ax.legend()
    figs.append(("Component torques", _save(fig, out_dir / "torques.png")))

    fig, ax = plt.subplots(2, 1, figsize=(10, 4.5), sharex=True)
    ax[0].plot(t, tr["soc_pct"], lw=0.9)
    ax[0].axhline(65, ls=":", c="gray")
    ax[0].axhline(30, ls=":", c="gray")
    ax[0].set(ylabel="SoC [%]", title="SoC (Fig. 17) and energy mode (Fig. 18)")
    ax[1].step(t, [MODE_LEVEL.get(m, 0) for m in tr["energy_mode"]], where="post")
    ax[1].set(xlabel="t [s]", yticks=[1, 2, 3], yticklabels=["EV", "CS", "CD"])
    figs.append(("SoC and energy mode", _save(fig, out_dir / "soc_mode.png")))

    p = Params()
    eng = load_engine(p)
    area = optimal_area(eng, p)
    fig, ax = plt.subplots(figsize=(7, 5))
    n_grid, t_grid = np.meshgrid(eng.speed_rpm, eng.torque_Nm, indexing="ij")
    cs = ax.contour(n_grid, t_grid, eng.bsfc_g_per_kWh, levels=[195, 200, 205, 210, 220, 230, 240, 260],
                    colors="gray", linewidths=0.6)
    ax.clabel(cs, fontsize=7)
    ax.plot(eng.full_load_speed_rpm, eng.full_load_torque_Nm, "k", lw=1.2, label="full load")
    ax.fill_between(area.speed_rpm, area.te_min_Nm, area.te_max_Nm, alpha=0.15, label="optimal area")
    on = tr["eng_trq_Nm"] > 0
    ax.plot(tr["eng_spd_rpm"][on], tr["eng_trq_Nm"][on], "b*", ms=3, label="operating points")
    ax.set(xlabel="n [rpm]", ylabel="T [Nm]", title="Engine operating points (Fig. 19)", xlim=(600, 2200))
    ax.legend(fontsize=8)
    figs.append(("Engine operating points", _save(fig, out_dir / "engine_points.png")))

    fig, ax = plt.subplots(figsize=(10, 3.2))
    ax.plot(t, tr["fuel_L_cum"], label="diesel [L]")
    ax2 = ax.twinx()
    ax2.plot(t, tr["elec_kWh_cum"], c="tab:orange", label="electricity [kWh]")
    ax.set(xlabel="t [s]", ylabel="diesel [L]", title="Diesel and electricity (Fig. 20)")
    ax2.set_ylabel("electricity [kWh]")
    figs.append(("Diesel and electricity", _save(fig, out_dir / "consumption.png")))

    if bus:
        fig, ax = plt.subplots(figsize=(10, 3.0))
        ax.plot(bus["load_per_window_pct"], lw=0.8)
        ax.axhline(30, ls=":", c="r")
        ax.set(xlabel="window [s]", ylabel="bus load [%]",
               title=f"Bus load per 1 s (Fig. 22): avg {bus['load_avg_pct']:.2f} %, peak {bus['load_peak_pct']:.2f} %")
        figs.append(("Bus load", _save(fig, out_dir / "bus_load.png")))
    return figs


def run_warnings(summary: dict) -> list[str]:
    """What a user must not miss in a run: the battery ran empty (the run fails), the
    bus could not follow its cycle for more than 1 % of it."""
    out = []
    empty = summary.get("battery_empty_at_s")
    if empty is not None:
        out.append(f"the battery ran empty at t = {empty:g} s (lowest SoC {summary['soc_min_pct']:g} %): from "
                   "there on the plant is outside its model; the strategy did not sustain the charge on this cycle")
    behind = summary.get("behind_3kmh_s") or 0.0
    if behind > max(1.0, 0.01 * summary.get("sim_s", 0.0)):
        share = 100.0 * behind / max(summary.get("sim_s", 0.0), 1e-9)
        out.append(f"the bus was more than 3 km/h behind its cycle for {behind:g} s ({share:.0f} % of the run; "
                   f"at most {summary['v_err_max_kmh']:g} km/h): it cannot follow this cycle")
    return out


def write_report(out_dir: Path) -> Path:
    summary_path = out_dir / "summary.json"
    if not summary_path.is_file():
        raise UserError(f"{summary_path}: no summary (write one with `pyhil run`)")
    summary = json.loads(summary_path.read_text())
    # Only what this run wrote: a bus_stats.json of an earlier run in the same folder
    # is not this run's (the runner removes it; an old summary has no `files`).
    bus_path = out_dir / "bus_stats.json"
    ours = summary.get("files", ())
    bus = json.loads(bus_path.read_text()) if "bus_stats.json" in ours and bus_path.is_file() else None
    figs = make_plots(out_dir, read_trace(out_dir / "trace.csv"), bus)
    lines = [f"# Run report: {summary['scenario']} ({summary['bus']} bus)", ""]
    if not summary.get("complete", False):
        lines += ["**Incomplete run (interrupted): figures cover the part that ran.**", ""]
    notes = run_warnings(summary)
    if notes:
        lines += ["## Warnings", "", *[f"- **{n}**" for n in notes], ""]
    lines += ["| quantity | value |", "|---|---|"]
    for key, value in summary.items():
        if key not in STRUCTURED:
            lines.append(f"| {key} | {value} |")
    sw = summary["mode_switches"]
    lines += ["", f"Energy-mode switches: {len(sw)}"]
    lines += [f"- {s['t_s']:.1f} s: {s['from']} -> {s['to']}" for s in sw[:40]]
    if len(sw) > 40:
        lines.append(f"- ... {len(sw) - 40} more in summary.json")
    lines += ["", *fault_markdown(summary)]
    if bus:
        lines += ["", "## Bus statistics", "",
                  f"{bus['frames_per_s_avg']:.0f} frames/s, load avg {bus['load_avg_pct']} %, "
                  f"peak {bus['load_peak_pct']} %, error frames {bus['error_frames']}, values outside their "
                  f"signal's range (sent saturated) {bus.get('range_errors', 0)}"
                  + "".join(f"; {k} {v}" for k, v in bus.get("range_errors_by_signal", {}).items()) + ".", "",
                  "| ID | message | DBC cycle [ms] | mean | std | min | max |", "|---|---|---|---|---|---|---|"]
        for fid, s in bus["per_id"].items():
            lines.append(f"| {fid} | {s['name']} | {s['dbc_cycle_ms']} | {s['mean_ms']} | {s['std_ms']} | "
                         f"{s['min_ms']} | {s['max_ms']} |")
    lines.append("")
    for title, name in figs:
        lines += [f"## {title}", "", f"![{title}]({name})", ""]
    path = out_dir / "report.md"
    path.write_text("\n".join(lines))
    return path
