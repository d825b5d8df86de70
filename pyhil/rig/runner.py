"""Closed-loop runs: driver + plant + controller, over the `ideal` bus, the `sim` bus or
a python-can interface.

ideal: signals go straight into the controller's step function and its commands act
       in the same step (the paper's "Simulink only" case).
sim:   every signal travels in its DBC frame at its DBC cycle time (quantised, sampled
       and held), into the controller's frame-level API; the commands come back in the
       controller's frames and act from the next 10 ms step (pyhil.rig.nodes over
       pyhil.can.simbus; a python-can interface: over pyhil.can.transport).
Every bus reads the plant and drives it through the same mapping (pyhil.rig.io).

Every run is watched by the independent safety monitor (pyhil.rig.safety_monitor): the
summary's `safety_violations` counts what it found. A scenario's [[fault]] tables need
a bus (sim or CAN); their verdicts go to `fault_verdicts` (pyhil.rig.faultcheck).

Outputs (in `out_dir`): trace.csv (pyhil.rig.trace), summary.json, and for a bus run
bus_stats.json (for a CAN run also frames.blf and frames.log). What an earlier run left
in the same directory is removed first, so that nothing there belongs to another run;
summary.json's `files` lists this run's. A bus that cannot be opened fails the run
before anything is written.

When the controller dies during a CAN run, the rig runs on for the actuator nodes'
command timeout and a little more, so that trace and summary show the nodes zeroing
their torque (`controller_lost`), then stops with the error.
"""

from __future__ import annotations

import contextlib
import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pyhil.can.dbc import load_dbc
from pyhil.can.transport import CanRigError, parse_bus
from pyhil.controller import EnergyMode, RawInputs, Vcu, WorkMode, load_library
from pyhil.design import optimal_area
from pyhil.errors import UserError
from pyhil.plant.driver import PiDriver
from pyhil.plant.maps import load_engine
from pyhil.plant.params import Params
from pyhil.plant.powertrain import Commands, Plant
from pyhil.rig.io import Readings, actuate, read_sensors
from pyhil.rig.safety_monitor import BusView, CommandSample, SafetyLimits, SafetyMonitor
from pyhil.rig.scenario import BUS_MODES, Scenario
from pyhil.rig.trace import TraceWriter

DT_S = 0.01
KEY_ON_STEPS = 10  # the driver's pedal stays released for the first 0.1 s (see run)
COAST_EXTRA_STEPS = 3  # after a controller death: the command timeout, then this many steps
# Every file a run or its report may write (pyhil.report.run writes the report's).
RUN_FILES = ("summary.json", "trace.csv", "trace.mf4", "bus_stats.json", "frames.blf", "frames.log")
REPORT_FILES = ("report.md", "velocity.png", "power.png", "torques.png", "soc_mode.png", "engine_points.png",
                "consumption.png", "bus_load.png")


@dataclass
class RunResult:
    summary: dict
    trace_path: Path
    bus_stats: dict | None = None


def check_bus(bus: str) -> None:
    """Refuse a bus specification that cannot work, before a run writes anything."""
    if bus not in BUS_MODES:
        parse_bus(bus)


class Loop:
    """One run over `bus`."""

    def __init__(self, scenario: Scenario, bus: str, params: Params | None = None, lib=None,
                 attach: bool = False, inject=None) -> None:
        """`bus`: "ideal", "sim", or a python-can INTERFACE:CHANNEL[@BITRATE]
        (pyhil.can.transport); `attach`: use a controller already on that bus;
        `inject(step)`: extra frames to put on a real bus each step (fault tests)."""
        check_bus(bus)
        self.sc = scenario
        self.bus = bus
        if scenario.faults and bus == "ideal":
            raise UserError(f"scenario {scenario.name} injects faults into frames: run it on a bus "
                            "(--bus sim, or a CAN interface such as virtual:rig)")
        self.attach, self.inject = attach, inject
        self.transport = None  # the bus's transport (sim or python-can), once a run has started
        self.nodes = None  # the rig's nodes (bus runs), once a run has started
        self.params = params or Params()
        self.plant = Plant(self.params, scenario.mass_kg, scenario.grade_pct,
                           scenario.soc_initial_pct / 100.0, scenario.capacity_Ah)
        self.driver = PiDriver()
        self.vcu = Vcu(lib or load_library())
        t, v = scenario.cycle.time_s, scenario.cycle.speed_kmh / 3.6
        self.t_end = float(t[-1])
        self.n_steps = int(round(self.t_end / DT_S)) + 1
        steps = np.arange(self.n_steps) * DT_S
        # The reference and its segment slope (the driver's look-ahead), once per step.
        self.v_ref = np.interp(steps, t, v).tolist()
        slope = np.diff(v) / np.diff(t)
        self.a_ref = slope[np.clip(np.searchsorted(t, steps, side="right") - 1, 0, slope.size - 1)].tolist()
        area = optimal_area(load_engine(self.params), self.params)
        self.te_min, self.te_max = area.te_min, area.te_max
        self.area = area

    def _open_bus(self, out_dir: Path):
        """The transport and the rig's nodes (None, None for the ideal bus). A python-can
        bus is opened here, so a failure leaves `out_dir` untouched."""
        if self.bus == "ideal":
            return None, None
        from pyhil.rig.nodes import RigNodes

        if self.bus == "sim":
            from pyhil.can.simbus import SimBus

            db = load_dbc()
            transport = SimBus(self.vcu, db)
        else:
            from pyhil.can.transport import CanTransport

            transport = CanTransport(self.bus, out_dir, attach=self.attach, inject=self.inject)
            db = transport.db
        try:
            nodes = RigNodes(self.plant, transport, db, faults=self.sc.faults, calib=self.vcu.calib)
        except BaseException:
            transport.close()
            raise
        return transport, nodes

    def run(self, out_dir: Path, progress: Callable[[float], None] | None = None,
            on_inputs: Callable[[RawInputs], None] | None = None) -> RunResult:
        """`on_inputs` sees the controller's inputs of every step (ideal bus only): the
        golden vectors of pyhil.tools.golden are recorded through it."""
        transport, nodes = self._open_bus(out_dir)
        self.transport, self.nodes = transport, nodes
        can_run = transport is not None and nodes is not None and self.bus != "sim"
        try:
            out_dir.mkdir(parents=True, exist_ok=True)
            written = ["trace.csv", "summary.json"]
            if nodes is not None:
                written.append("bus_stats.json")
            if can_run:
                written += ["frames.blf", "frames.log"]
            for name in (*RUN_FILES, *REPORT_FILES):
                if name not in written or name not in RUN_FILES:  # an earlier run's
                    with contextlib.suppress(FileNotFoundError):
                        (out_dir / name).unlink()
            trace = TraceWriter(out_dir / "trace.csv")
        except BaseException:
            if transport is not None:
                transport.close()
            raise
        p, drv, vcu = self.plant, self.driver, self.vcu
        readings = Readings()
        cmd = Commands()
        monitor = view = None
        if nodes is not None:
            monitor = nodes.monitor
        else:
            limits = SafetyLimits.from_calib(vcu.calib, self.params.vehicle.final_drive_ratio)
            view = BusView(load_dbc(), limits)
            monitor = SafetyMonitor(p, view, limits)
        n_steps = self.n_steps
        v_refs, a_refs = self.v_ref, self.a_ref
        every = max(1, int(round(1.0 / (self.sc.trace_hz * DT_S))))
        stats = _Stats(self)
        complete = False
        failure: Exception | None = None
        lost: dict | None = None
        coast_to = n_steps
        lift_off = bool(self.sc.driver_releases)
        # What the trace shows of the controller before its first step: its initial modes.
        modes: tuple = (EnergyMode.EV, WorkMode.SAFE, 0.0)
        acc = 0.0
        flags = 0
        wall0 = time.perf_counter()
        k = 0
        try:
            for k in range(n_steps):
                t = k * DT_S
                v_ref = v_refs[k]
                # The state at t, before step k (after a controller death: every step).
                if k % every == 0 or lost is not None:
                    if nodes is not None:
                        flags = nodes.fault_flags()
                    trace.row(stats.trace_row(t, v_ref, modes, acc, flags))
                    if k > coast_to:
                        raise nodes.lost
                # Key-on: the driver waits for the controller before pressing the pedal (a
                # pedal already down at its start is a stuck one to it: no drive torque
                # until a release, which a PI driver behind from the start never gives).
                acc = drv.step(v_ref, p.body.v_mps, a_refs[k], DT_S) if k >= KEY_ON_STEPS else 0.0
                if lift_off and acc > 0.0 and self.sc.accelerator_released(t):
                    acc = 0.0  # a scripted lift-off (scenario [driver])
                if nodes is None:
                    o = vcu.step(read_sensors(p, acc, readings))  # the binding converts the units
                    raw = vcu.last_raw_inputs()
                    if on_inputs is not None:
                        on_inputs(raw)
                    actuate(o, cmd)
                    modes = (o.energy_mode, o.work_mode, o.td_Nm)
                    flags = o.fault_flags
                    view.direct(k, raw.acc_pedal_pml, raw.brk_pedal_pml)
                    monitor.check(k, CommandSample(cmd.tm_trq_Nm, cmd.isg_trq_Nm, cmd.eng_trq_Nm, cmd.eng_on,
                                                   cmd.clutch, cmd.brk_wheel_Nm))
                else:
                    modes = nodes.step(t, acc, cmd)  # fills cmd with last step's commands
                    if nodes.lost is not None and lost is None:
                        # Run on for the nodes' command timeout, then stop with the error.
                        timeout_ms = nodes.actuators.timeout_ms
                        lost = {"t_s": round(t, 2), "command_timeout_ms": timeout_ms,
                                "tm_trq_Nm_at_loss": round(cmd.tm_trq_Nm, 1)}
                        coast_to = k + int(timeout_ms / 10) + COAST_EXTRA_STEPS
                p.step(cmd, DT_S)
                stats.step(t, v_ref, modes)
                if progress is not None and k % 100 == 0:
                    progress(t)
            complete = True
        except KeyboardInterrupt:
            pass
        except CanRigError as exc:  # a bus or controller failure: keep what was written
            failure = exc
        finally:
            trace.close()
            controller_report = transport.close() if transport is not None else ""
        wall = time.perf_counter() - wall0
        bus_stats = nodes.statistics() if nodes is not None else None
        summary = stats.summary(k * DT_S, wall, complete, bus_stats)
        summary.update(monitor.verdicts.summary())
        if nodes is not None and nodes.recorder is not None:
            verdicts = nodes.recorder.verdicts()
            summary["fault_verdicts"] = verdicts
            summary["faults_pass"] = all(v["pass"] for v in verdicts) and monitor.verdicts.total == 0
        if lost is not None:
            # How old the last valid command was when the nodes acted on zero torque.
            lost["plant_torque_zero_after_ms"] = nodes.lost_zero_ms
            summary["controller_lost"] = lost
        if can_run:
            summary["controller_report"] = controller_report
        if failure is not None:
            summary["error"] = str(failure)
        summary["files"] = written
        (out_dir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
        if bus_stats is not None:
            (out_dir / "bus_stats.json").write_text(json.dumps(bus_stats, indent=2) + "\n")
        if failure is not None:
            raise failure
        return RunResult(summary, out_dir / "trace.csv", bus_stats)


BEHIND_KMH = 3.0  # "behind the cycle": slower than it by more than this


class _Stats:
    """Per-step accumulators for summary.json."""

    def __init__(self, loop: Loop) -> None:
        self.loop = loop
        self.soc0 = loop.plant.battery.soc * 100.0
        self.soc_min = self.soc_max = self.soc0
        self.switches: list[dict] = []
        self.mode: int | None = None
        self.first_mode: int | None = None  # the controller's first energy mode out of its key-on safe stop
        self.err_max = 0.0
        self.err_sq = 0.0
        self.behind_steps = 0  # steps more than BEHIND_KMH slower than the cycle
        self.empty_at_s: float | None = None  # the first time the SoC fell below 0
        self.n = 0
        self.engine_on_steps = 0
        self.engine_in_area = 0
        self.engine_bsfc_ok = 0
        self.distance_m = 0.0

    def step(self, t: float, v_ref_mps: float, modes: tuple) -> None:
        p = self.loop.plant
        soc = p.battery.soc * 100.0
        if soc < self.soc_min:
            self.soc_min = soc
            if soc < 0.0 and self.empty_at_s is None:
                self.empty_at_s = t
        elif soc > self.soc_max:
            self.soc_max = soc
        em = modes[0]
        if self.mode is None and modes[1] == WorkMode.SAFE:
            pass  # key-on: no energy mode decided until the sources are in (the SoC 20 ms after the start)
        elif em != self.mode:
            if self.mode is None:
                self.first_mode = em
            else:
                self.switches.append({"t_s": round(t, 2), "from": EnergyMode(self.mode).name,
                                      "to": EnergyMode(em).name})
            self.mode = em
        v = p.body.v_mps
        e = (v_ref_mps - v) * 3.6
        if e > BEHIND_KMH:
            self.behind_steps += 1
        e = e if e >= 0.0 else -e
        if e > self.err_max:
            self.err_max = e
        self.err_sq += e * e
        self.n += 1
        self.distance_m += v * DT_S
        te = p.eng_trq_Nm
        if te > 0.0:
            n = p.eng_spd_rpm
            self.engine_on_steps += 1
            if self.loop.te_min(n) - 1.0 <= te <= self.loop.te_max(n) + 1.0:
                self.engine_in_area += 1
            if p.engine.bsfc(n, te) <= 230.0:
                self.engine_bsfc_ok += 1

    def trace_row(self, t: float, v_ref_mps: float, modes: tuple, acc: float, flags: int) -> tuple:
        p = self.loop.plant
        n_tm = p.body.shaft_rpm()
        td = modes[2]
        p_dem = td * n_tm * math.pi / 30.0 / 1e3
        p_out = (p.tm_trq_Nm + (p.eng_trq_Nm + p.isg_trq_Nm if p.clutch else 0.0)) * n_tm * math.pi / 30e3
        bsfc = p.engine.bsfc(p.eng_spd_rpm, p.eng_trq_Nm) if p.eng_trq_Nm > 0 else ""
        return (
            f"{t:.2f}", f"{v_ref_mps * 3.6:.3f}", f"{p.body.v_mps * 3.6:.3f}", f"{p.battery.soc * 100:.4f}",
            EnergyMode(modes[0]).name, WorkMode(modes[1]).name, int(p.clutch), f"{p.eng_spd_rpm:.1f}",
            f"{p.eng_trq_Nm:.1f}", f"{p.isg_trq_Nm:.1f}", f"{n_tm:.1f}", f"{p.tm_trq_Nm:.1f}",
            f"{p.brk_Nm:.0f}", f"{p.batt_W / 1e3:.3f}", f"{p.fuel_L:.5f}",
            f"{p.battery.energy_kWh:.5f}", f"{p_dem:.3f}", f"{p_out:.3f}", f"{acc:.4f}",
            f"{bsfc:.1f}" if bsfc != "" else "", int(flags),
        )

    def _soc_energy_kWh(self) -> float:
        b = self.loop.plant.battery
        return (self.soc0 / 100.0 - b.soc) * b.capacity_Ah * b.voc(0.5) / 1000.0

    def summary(self, sim_s: float, wall_s: float, complete: bool, bus: dict | None) -> dict:
        p = self.loop.plant
        km = self.distance_m / 1000.0
        per100 = 100.0 / km if km > 0.01 else None  # no per-distance figures standing still

        def per_100km(x: float) -> float | None:
            return round(x * per100, 3) if per100 is not None else None

        on = max(self.engine_on_steps, 1)
        return {
            "scenario": self.loop.sc.name,
            "bus": self.loop.bus,
            "distance_km": round(km, 4),
            "fuel_L": round(p.fuel_L, 4),
            "fuel_L_per_100km": per_100km(p.fuel_L),
            "elec_kWh": round(p.battery.energy_kWh, 4),
            "elec_kWh_per_100km": per_100km(p.battery.energy_kWh),
            # The energy a recharge must restore: SoC drop x capacity x nominal voltage
            # (eq. 14's integral also counts what the APU charged and CD spent again).
            "elec_kWh_from_soc": round(self._soc_energy_kWh(), 4),
            "elec_kWh_from_soc_per_100km": per_100km(self._soc_energy_kWh()),
            "soc_initial_pct": round(self.soc0, 3),
            "soc_final_pct": round(p.battery.soc * 100.0, 3),
            "soc_min_pct": round(self.soc_min, 3),
            "soc_max_pct": round(self.soc_max, 3),
            "energy_mode_first": None if self.first_mode is None else EnergyMode(self.first_mode).name,
            "mode_switches": self.switches,
            "v_err_max_kmh": round(self.err_max, 3),
            "v_err_rms_kmh": round(math.sqrt(self.err_sq / max(self.n, 1)), 4),
            "behind_3kmh_s": round(self.behind_steps * DT_S, 2),
            # None, or when the SoC fell below 0 %: from there on the plant is outside
            # its model (the pack cannot deliver what it was asked) and the run fails.
            "battery_empty_at_s": None if self.empty_at_s is None else round(self.empty_at_s, 2),
            "engine_on_s": round(self.engine_on_steps * DT_S, 2),
            "engine_points_in_optimal_area_pct": round(100.0 * self.engine_in_area / on, 2),
            "engine_points_bsfc_le_230_pct": round(100.0 * self.engine_bsfc_ok / on, 2),
            "bus_load_avg_pct": bus["load_avg_pct"] if bus else None,
            "bus_load_peak_pct": bus["load_peak_pct"] if bus else None,
            "error_frames": bus["error_frames"] if bus else 0,
            # Values outside their DBC signal's range, sent saturated (bus runs; by
            # signal in bus_stats.json).
            "range_errors": bus["range_errors"] if bus else None,
            "sim_s": round(sim_s, 2),
            "wall_s": round(wall_s, 3),
            "complete": complete,
        }
