"""Hypothesis state machine over random drives: the strategy's invariants hold always.

Profiles (tests/conftest.py): `ci` by default, `--hypothesis-profile=long` for more.
"""

from __future__ import annotations

import math
from dataclasses import replace

import hypothesis.strategies as st
from conftest import Area
from hypothesis import note
from hypothesis.stateful import RuleBasedStateMachine, initialize, invariant, rule

from pyhil.controller import SRC_ALL, EnergyMode, Fault, Inputs, Outputs, Src, Vcu, WorkMode, load_library

LIB = load_library()
ENG_SPD_MAX_RPM = Vcu.default_calib(LIB).eng_spd_max_rpm  # above it the clutch opens
AREA = Area()
ETA = 0.90
AUX_KW = 3.0
TOL_NM = 2.0


def elec_kw(trq_nm: float, n_rpm: float) -> float:
    mech = trq_nm * abs(n_rpm) * math.pi / 30 / 1e3
    return mech / ETA if mech > 0 else mech * ETA


class Drive(RuleBasedStateMachine):
    def __init__(self) -> None:
        super().__init__()
        self.vcu = Vcu(LIB)
        self.inp = Inputs()
        self.history: list[Inputs] = []
        self.outs: list[Outputs] = []
        self.prev: Outputs | None = None
        self.out: Outputs | None = None
        self.charge_now = False
        self.wait_release = True  # after init, a reset or a safe stop: until the driver lifts

    @initialize(soc=st.floats(0, 100), v=st.floats(0, 80))
    def start(self, soc: float, v: float) -> None:
        self.inp = Inputs(soc_pct=soc, veh_spd_kmh=v, tm_spd_rpm=AREA.rpm(v))
        self.step()

    def step(self, n: int = 1) -> None:
        for _ in range(n):
            self.prev = self.out
            self.history.append(self.inp)
            i = self.inp
            pedal_ok = bool(i.valid & Src.PEDAL)
            released = pedal_ok and round(i.acc_pedal_pct * 10) <= 5  # the deadband, in pml as sent
            self.out = self.vcu.step(self.inp)
            self.outs.append(self.out)
            cut = (not (i.valid & Src.TM) or not (i.valid & Src.BMS) or not (i.valid & Src.TM_LIM)
                   or not (i.valid & Src.BMS_LIM) or not pedal_ok or self.out.work_mode == WorkMode.SAFE)
            if cut:
                self.wait_release = True
            elif released:
                self.wait_release = False
            self.check_step()
            self.inp = replace(self.inp, charge_event=False)

    @rule(v=st.floats(0, 80), acc=st.floats(0, 100), brk=st.floats(0, 100) | st.just(0.0),
          n=st.integers(1, 30))
    def drive(self, v: float, acc: float, brk: float, n: int) -> None:
        self.inp = replace(self.inp, veh_spd_kmh=v, tm_spd_rpm=AREA.rpm(v), acc_pedal_pct=acc,
                           brk_pedal_pct=brk)
        self.step(n)

    @rule(delta=st.floats(-1.0, 1.0), n=st.integers(1, 20))
    def soc_drift(self, delta: float, n: int) -> None:
        self.inp = replace(self.inp, soc_pct=min(100.0, max(0.0, self.inp.soc_pct + delta)))
        self.step(n)

    @rule(soc=st.floats(0, 100), n=st.integers(1, 10))
    def soc_jump(self, soc: float, n: int) -> None:
        self.inp = replace(self.inp, soc_pct=soc)
        self.step(n)

    @rule(tm=st.floats(0, 3000), tg=st.floats(0, 3000), ig=st.floats(0, 3000),
          pd=st.floats(0, 300), pc=st.floats(0, 300), n=st.integers(1, 10))
    def limits(self, tm: float, tg: float, ig: float, pd: float, pc: float, n: int) -> None:
        self.inp = replace(self.inp, tm_trq_mot_max_Nm=tm, tm_trq_gen_max_Nm=tg,
                           isg_trq_gen_max_Nm=ig, p_dis_max_kW=pd, p_chg_max_kW=pc)
        self.step(n)

    @rule(soc=st.floats(0, 100))
    def plug_in_charge(self, soc: float) -> None:
        self.inp = replace(self.inp, soc_pct=soc, charge_event=True)
        self.step()

    @rule(v=st.floats(0.5, 20), brk=st.floats(0, 100), n=st.integers(1, 20))
    def roll_back(self, v: float, brk: float, n: int) -> None:
        """Rolling backwards (negative shaft speed; the wheel sensor gives the magnitude)."""
        self.inp = replace(self.inp, veh_spd_kmh=v, tm_spd_rpm=-AREA.rpm(v), acc_pedal_pct=0.0, brk_pedal_pct=brk)
        self.step(n)

    @rule()
    def reset(self) -> None:
        """A controller reset mid-drive (watchdog, brown-out): vcu_init."""
        self.vcu.reset()
        self.history.append(None)
        self.outs.append(None)
        self.prev = self.out = None
        self.wait_release = True
        self.step()

    @rule(mask=st.integers(0, SRC_ALL), n=st.integers(1, 5))
    def sources(self, mask: int, n: int) -> None:
        self.inp = replace(self.inp, valid=mask)
        self.step(n)
        self.inp = replace(self.inp, valid=SRC_ALL)

    def check_step(self) -> None:
        o, p, i = self.out, self.prev, self.history[-1]
        assert o is not None and i is not None
        note(f"in={i} out={o}")
        soc = o.soc_used_pct
        # Energy modes (Fig. 6): forbidden switches, and required ones within the task.
        if p is not None and o.energy_mode == EnergyMode.EV and p.energy_mode != EnergyMode.EV:
            assert i.charge_event, "EV re-entered without a charge event"
        if p is not None and p.energy_mode == EnergyMode.EV and o.energy_mode != EnergyMode.EV:
            assert soc <= 65.0 or i.charge_event, "EV left above SoC_CD"
        if p is not None and o.work_mode != WorkMode.SAFE and not i.charge_event:
            if p.energy_mode == EnergyMode.EV and soc <= 65.0:
                assert o.energy_mode != EnergyMode.EV, "EV kept at or below SoC_CD"
            if p.energy_mode == EnergyMode.CD and soc < 30.0:
                assert o.energy_mode == EnergyMode.CS, "CD kept below SoC_CS"
            if p.energy_mode == EnergyMode.CS and soc > 31.0:
                assert o.energy_mode == EnergyMode.CD, "CS kept above SoC_CS + o"
        if p is not None and o.energy_mode == EnergyMode.CS and p.energy_mode != EnergyMode.CS:
            assert o.soc_used_pct < 30.0 or i.charge_event, "CS entered at or above SoC_CS"
        if p is not None and p.energy_mode == EnergyMode.CS and o.energy_mode == EnergyMode.CD:
            assert o.soc_used_pct > 31.0 or i.charge_event, "CS left at or below SoC_CS + o"
        # Who may run.
        if o.energy_mode == EnergyMode.EV:
            assert o.tm_trq_Nm >= 0, "regenerative torque in EV"
            assert o.eng_trq_Nm == 0 and not o.clutch_closed
        if o.energy_mode != EnergyMode.CS:
            assert o.isg_trq_Nm == 0, "ISG torque outside CS"
        if o.work_mode == WorkMode.SAFE:
            assert o.tm_trq_Nm == o.isg_trq_Nm == o.eng_trq_Nm == 0 and not o.clutch_closed
        # Safety rules (docs/safety.md), from the inputs alone.
        drive = o.tm_trq_Nm + (o.eng_trq_Nm + o.isg_trq_Nm if o.clutch_closed else 0.0)
        brk_pml = min(round(i.brk_pedal_pct * 10), 1000)  # as sent; 5 pml is the deadband
        if i.valid & Src.PEDAL and brk_pml > 5:
            assert drive <= 0, "brake pressed, drive torque positive"
        if self.wait_release:
            assert drive <= 0, "drive torque before the driver released the accelerator"
        if o.tm_trq_Nm < 0:
            assert round(i.tm_spd_rpm) > 30, "regenerative torque not opposing the rotation"
        if o.eng_trq_Nm > 0:
            n_e = round(i.eng_spd_rpm) if i.eng_spd_rpm is not None else None
            assert n_e is None or n_e >= 1200, "engine fuelled below its minimum speed"
            if o.clutch_closed:
                assert round(i.tm_spd_rpm) >= 1200, "engine on the shaft below its minimum speed"
        if o.clutch_closed:
            assert round(i.tm_spd_rpm) >= 500, "clutch closed below the hold speed"
        # Clutch hysteresis: with everything healthy and the layer quiet, it opens only
        # below the off speed (or below the regen hold while braking).
        if (p is not None and p.clutch_closed and not o.clutch_closed and i.valid == SRC_ALL
                and not o.fault_flags & (Fault.SAFETY_CLAMP | Fault.SPEED_IMPLAUSIBLE)
                and o.energy_mode != EnergyMode.EV and o.work_mode != WorkMode.SAFE):
            v_used = i.veh_spd_kmh
            shaft = abs(round(i.tm_spd_rpm))
            assert v_used < 38.0 + 0.01 or shaft > ENG_SPD_MAX_RPM, "clutch opened above the off speed"
            if o.td_Nm < 0:
                assert v_used < 20.0 + 0.01 or shaft > ENG_SPD_MAX_RPM, "clutch opened in high-speed regen above the hold"
        # Clutch: closes only at or above the speed threshold (wheel speed as used).
        if o.clutch_closed and (p is None or not p.clutch_closed):
            v_used = i.veh_spd_kmh if i.valid & Src.SPEED else AREA.params.vehicle.kmh_from_shaft_rpm(
                abs(i.tm_spd_rpm))
            assert v_used >= 42.0 - 0.01, "clutch closed below the speed threshold"
        self.check_limits(o, i)

    def check_limits(self, o: Outputs, i: Inputs) -> None:
        n_tm = round(i.tm_spd_rpm)  # the controller sees whole rpm
        tm_mot = min(i.tm_trq_mot_max_Nm, AREA.tm.max_torque(n_tm)) if i.valid & Src.TM_LIM else 0.0
        tm_gen = min(i.tm_trq_gen_max_Nm, AREA.tm.max_torque(n_tm)) if i.valid & Src.TM_LIM else 0.0
        assert -tm_gen - TOL_NM <= o.tm_trq_Nm <= tm_mot + TOL_NM, "drive motor beyond its limit"
        n_eng = n_tm if o.clutch_closed else o.eng_spd_req_rpm
        if o.isg_trq_Nm:
            isg_lim = min(i.isg_trq_gen_max_Nm, AREA.isg.max_torque(n_eng))
            assert -o.isg_trq_Nm <= isg_lim + TOL_NM, "ISG beyond its limit"
            assert o.isg_trq_Nm < 0, "the ISG only generates in this strategy"
        if o.eng_trq_Nm:
            assert o.eng_on
            assert o.eng_trq_Nm <= AREA.full_load(n_eng) + TOL_NM, "engine beyond full load"
            if not o.fault_flags & Fault.SAFETY_CLAMP:  # the strategy's choice, not the safety layer's cut
                assert o.eng_trq_Nm >= AREA.te_min(n_eng) - TOL_NM, "engine below its optimal area"
            if o.eng_trq_Nm > AREA.te_max(n_eng) + TOL_NM:
                # Only for driving priority: the demand itself is above the area.
                assert o.td_Nm > AREA.te_max(n_eng) and o.eng_trq_Nm <= o.td_Nm + TOL_NM
        # Battery power limits, with the controller's electric-power estimate (the APU
        # table uses the ISG map's efficiency, hence the relative tolerance). A lost
        # limits frame counts as zero power available.
        lim_ok = bool(i.valid & Src.BMS_LIM)
        dis_lim = (i.p_dis_max_kW if lim_ok else 0.0) - AUX_KW
        chg_lim = (i.p_chg_max_kW if lim_ok else 0.0) + AUX_KW
        p_tm, p_isg = elec_kw(o.tm_trq_Nm, n_tm), elec_kw(o.isg_trq_Nm, n_eng)
        tol = 0.5 + 0.03 * (abs(p_tm) + abs(p_isg))
        assert p_tm + p_isg <= max(dis_lim, 0.0) + tol, "discharge limit exceeded"
        assert p_tm + p_isg >= -chg_lim - tol, "charge limit exceeded"
        assert o.brk_fric_wheel_Nm >= 0

    @invariant()
    def friction_brake_covers_the_pedal(self) -> None:
        """The pedal's brake demand is met at once: friction plus regeneration."""
        o, i = self.out, self.history[-1] if self.history else None
        if o is None or i is None or not i.valid & Src.PEDAL or round(i.brk_pedal_pct * 10) <= 5:
            return
        demand = min(round(i.brk_pedal_pct * 10), 1000) / 1000.0 * 6700.0
        regen = max(-(o.tm_trq_Nm + (o.eng_trq_Nm + o.isg_trq_Nm if o.clutch_closed else 0.0)), 0.0)
        assert o.brk_fric_wheel_Nm / 5.33 + regen >= demand - 20.0, "brake demand not met in the task"

    def teardown(self) -> None:
        """Identical inputs give identical outputs: replay into a fresh controller
        (with the resets where they happened)."""
        fresh = Vcu(LIB)
        for k, inp in enumerate(self.history):
            if inp is None:
                fresh.reset()
                continue
            assert fresh.step(inp) == self.outs[k], f"step {k} differs on replay"


TestDrive = Drive.TestCase
