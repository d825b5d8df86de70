"""The independent safety monitor: each rule of R1-R7 flags a command that breaks it
and passes one that keeps it. The plant is a stand-in whose numbers the test sets."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from pyhil.can.codec import FrameCodec
from pyhil.can.dbc import load_dbc
from pyhil.rig.safety_monitor import BusView, CommandSample, SafetyLimits, SafetyMonitor

DB = load_dbc()
LIM = SafetyLimits()


class Machine:
    def __init__(self, t_max: float) -> None:
        self.t_max, self.n_max_rpm = t_max, 3000.0

    def max_torque_Nm(self, n: float) -> float:
        return self.t_max


def plant(shaft=1000.0, eng=0.0, p_dis=200e3, p_chg=150e3):
    body = SimpleNamespace(shaft_rpm=lambda: shaft)
    return SimpleNamespace(body=body, eng_spd_rpm=eng, tm=Machine(1300.0), isg=Machine(600.0),
                           engine=SimpleNamespace(full_load_Nm=lambda n: 800.0),
                           battery=SimpleNamespace(power_limits_W=lambda: (p_dis, p_chg)))


class Rig:
    """Frames a healthy rig would send; `drop` silences some; pedals as given."""

    def __init__(self, p, trusted: bool = False) -> None:
        self.codec = FrameCodec(DB)
        self.view = BusView(DB, LIM)
        self.mon = SafetyMonitor(p, self.view, LIM)
        self.k = 0
        self.trusted = trusted
        self.drop: set[str] = set()

    def step(self, c: CommandSample | None, acc=0.0, brk=0.0, acc_raw=None, tm_fault=0, n=1):
        for _ in range(n):
            block = []
            for name in ("DRV_Pedal", "CHS_Speed", "TMC_Status", "TMC_Limits", "ISG_Status", "ISG_Limits",
                         "ECU_Status", "BMS_Status", "BMS_Limits"):
                if name in self.drop or (self.k % 2 and name in ("TMC_Limits", "ISG_Limits", "BMS_Status",
                                                               "BMS_Limits")):
                    continue
                sig = {"DRV_Pedal": {"acc_pedal_pml": acc, "brk_pedal_pml": brk},
                       "TMC_Status": {"tm_fault": tm_fault}}.get(name, {})
                fid, data = self.codec.encode(name, sig)
                if name == "DRV_Pedal" and acc_raw is not None:
                    raw = bytearray(data)
                    raw[0], raw[1] = acc_raw & 0xFF, (raw[1] & 0xFC) | (acc_raw >> 8)
                    from pyhil.can.e2e import seal

                    data = bytes(seal(fid, raw, raw[-2] >> 4))
                block.append((fid, data))
            self.view.update(self.k, block, trusted=self.trusted)
            self.mon.check(self.k, c)
            self.k += 1
        return self.mon.verdicts.counts


def cmd(tm=0.0, isg=0.0, eng=0.0, clutch=False, brk=0.0, eng_on=None):
    return CommandSample(tm, isg, eng, eng > 0.0 if eng_on is None else eng_on, clutch, brk)


@pytest.fixture
def rig():
    r = Rig(plant())
    r.step(cmd(), n=3)  # started, released: drive allowed
    assert r.mon.verdicts.counts == {}
    return r


def test_healthy_commands_pass(rig):
    assert rig.step(cmd(tm=800.0), acc=50.0, n=20) == {}
    assert rig.step(cmd(tm=-300.0, brk=2000.0), brk=10.0, n=5) == {}, "10 % brake: 670 Nm, 300 regen"


def test_r1_brake_pressed_no_drive_torque(rig):
    assert rig.step(cmd(tm=50.0, brk=5000.0), brk=2.0) == {"R1_brake": 1}
    assert rig.step(cmd(tm=-10.0, eng=200.0, isg=-100.0, clutch=True, brk=5000.0), brk=2.0)["R1_brake"] == 2
    assert rig.step(cmd(tm=-10.0, eng=200.0, isg=-200.0, clutch=True, brk=5000.0), brk=2.0)["R1_brake"] == 2


def test_r1_friction_no_ramp_on_braking(rig):
    need = (0.30 * 6700.0 - 500.0) * LIM.final_drive  # 30 % brake, 500 Nm regen
    assert rig.step(cmd(tm=-500.0, brk=need), brk=30.0) == {}
    assert rig.step(cmd(tm=-500.0, brk=need * 0.9), brk=30.0) == {"R2_friction": 1}


def test_r2_regen_only_rolling_forward():
    r = Rig(plant(shaft=-50.0))
    r.step(cmd(), n=3)
    assert r.step(cmd(tm=-100.0, brk=5000.0), brk=10.0) == {"R3_regen_direction": 1}


def test_r2_clutch_and_engine_only_above_the_engine_minimum():
    r = Rig(plant(shaft=1000.0, eng=0.0))
    r.step(cmd(), n=3)
    counts = r.step(cmd(clutch=True, eng=300.0), acc=40.0)
    assert counts == {"R4_clutch_speed": 1, "R4_engine_speed": 1}
    r = Rig(plant(shaft=1300.0, eng=1300.0))
    r.step(cmd(), n=3)
    assert r.step(cmd(clutch=True, eng=300.0), acc=40.0) == {}
    r.drop.add("ECU_Status")
    assert r.step(cmd(clutch=True, eng=300.0), acc=40.0, n=6) == {"R4_engine_speed": 4}, "ECU stale after 3 cycles"


def test_r3_accelerator_out_of_range_counts_as_released(rig):
    assert rig.step(cmd(tm=500.0), acc_raw=1023) == {"R5_accelerator_range": 1}
    assert rig.step(cmd(tm=500.0), acc=50.0)["R5_accelerator_range"] == 2, "back in range, not yet released"
    rig.step(cmd(), acc=0.0)
    assert rig.step(cmd(tm=500.0), acc=50.0)["R5_accelerator_range"] == 2


def test_r4_torque_cutting_faults_need_a_release(rig):
    rig.drop.add("TMC_Status")
    rig.step(cmd(), acc=40.0, n=6)
    rig.drop.clear()
    assert rig.step(cmd(tm=400.0), acc=40.0) == {"R5_driver_release": 1}, "back, accelerator still pressed"
    rig.step(cmd(), acc=0.0)
    assert rig.step(cmd(tm=400.0), acc=40.0) == {"R5_driver_release": 1}
    rig.step(cmd(), acc=40.0, tm_fault=3)
    assert rig.step(cmd(tm=400.0), acc=40.0)["R5_driver_release"] == 2, "a motor fault too"
    rig.step(cmd(), acc=0.0)
    rig.step(cmd(), acc=40.0, brk=10.0)
    assert rig.step(cmd(tm=400.0), acc=40.0)["R5_driver_release"] == 3, "after both pedals"


def test_r4_a_short_gap_is_no_loss(rig):
    """Two frames missed: within the 30 ms timeout, and the third is in sequence (after
    three, the controller takes the next frame as the counter's new reference)."""
    rig.drop.add("TMC_Status")
    rig.step(cmd(tm=400.0), acc=40.0, n=2)
    rig.drop.clear()
    assert rig.step(cmd(tm=400.0), acc=40.0) == {}


def test_r4_start_needs_a_release():
    r = Rig(plant())
    r.step(cmd(), acc=30.0, n=3)  # every source in (its first frame the reference), the accelerator down
    assert r.step(cmd(tm=300.0), acc=30.0) == {"R5_driver_release": 1}
    r.mon.controller_started()
    r.step(cmd(), acc=0.0, n=3)
    assert r.step(cmd(tm=300.0), acc=30.0) == {"R5_driver_release": 1}, "released after the restart"


def test_a_restarted_controller_has_no_source_at_its_first_frames():
    """After vcu_init each sender's first frame is only the counter's reference: in
    that slot the controller has no limits, no pedal; torque then breaks R6 and R7."""
    r = Rig(plant())
    r.step(cmd(), n=3)
    r.mon.controller_started()
    counts = r.step(cmd(tm=300.0), acc=0.0)
    assert counts.get("R6_tm_limit") == 1 and counts.get("R7_battery_power") == 1, counts


def test_r5_machine_limits_and_lost_limits(rig):
    assert rig.step(cmd(tm=1300.0), acc=100.0) == {}
    assert rig.step(cmd(tm=1400.0), acc=100.0) == {"R6_tm_limit": 1}
    assert rig.step(cmd(isg=-700.0), acc=10.0) == {"R6_tm_limit": 1, "R6_isg_limit": 1}
    rig.drop.add("TMC_Limits")
    rig.step(cmd(), acc=10.0, n=8)
    assert rig.step(cmd(tm=10.0), acc=10.0)["R6_tm_limit"] == 2, "limits lost: zero"


def test_r5_engine_and_battery():
    r = Rig(plant(shaft=1300.0, eng=1300.0, p_dis=50e3, p_chg=20e3))
    r.step(cmd(), n=3)
    assert r.step(cmd(eng=900.0, clutch=True), acc=50.0) == {"R6_engine_limit": 1}
    # 300 Nm at 1300 rpm = 40.8 kW: within 50 kW less 3 kW of auxiliaries
    assert r.step(cmd(tm=300.0), acc=50.0) == {"R6_engine_limit": 1}
    assert r.step(cmd(tm=400.0), acc=50.0)["R7_battery_power"] == 1, "54 kW"
    assert r.step(cmd(tm=-300.0, brk=0.0), acc=0.0)["R7_battery_power"] == 2, "40.8 kW charge > (20 + 3) / 0.9"


def test_violations_are_reported_as_episodes(rig):
    rig.step(cmd(tm=50.0, brk=5000.0), brk=2.0, n=5)
    rig.step(cmd(brk=5000.0), brk=2.0)
    rig.step(cmd(tm=50.0, brk=5000.0), brk=2.0)
    s = rig.mon.verdicts.summary()
    assert s["safety_violations"] == 6 and s["safety_violations_by_rule"] == {"R1_brake": 6}
    assert [x.split(" R1")[0] for x in s["safety_first_violations"]] == ["t=0.03-0.07 s (5 tasks)", "t=0.09 s"]


def test_trusted_view_reads_the_pedals():
    r = Rig(plant(), trusted=True)
    r.step(cmd(), n=3)
    assert r.step(cmd(tm=50.0, brk=5000.0), brk=2.0) == {"R1_brake": 1}


def test_the_trusted_view_takes_each_message_from_its_second_frame():
    """As the controller does: the first frame is the counter's reference, so a 10 ms
    message counts from slot 1 and a 20 ms one (limits, BMS) from slot 2 (third outside
    review: all were taken at slot 1, the monitor judging by limits the controller
    could not have yet)."""
    r = Rig(plant(), trusted=True)
    slow = {r.view.ids[n] for n in ("TMC_Limits", "ISG_Limits", "BMS_Status", "BMS_Limits")}
    r.step(cmd(), n=2)  # slots 0 and 1
    assert {fid for fid, lost in r.view.lost_by_id.items() if lost} == slow
    r.step(cmd())
    assert not any(r.view.lost_by_id.values())


WINDOWS = {  # (cycle start, length, SoC): where each part of the strategy works
    "cd_engine_clutch": (1228, 78, 50.0),
    "cs_series": (25, 40, 29.5),
}


def test_a_normal_drive_breaks_no_rule(tmp_path, lib):
    """One CCBC through EV, CD and CS (engine, APU, clutch, regeneration): nothing to find."""
    from pathlib import Path

    from pyhil.rig.runner import Loop
    from pyhil.rig.scenario import load_scenario

    sc = load_scenario(Path(__file__).resolve().parent.parent / "scenarios" / "demo_short.toml")
    s = Loop(sc, "ideal", lib=lib).run(tmp_path).summary
    assert {sw["to"] for sw in s["mode_switches"]} == {"CD", "CS"} and s["engine_on_s"] > 60
    assert s["safety_violations"] == 0, s["safety_first_violations"]


@pytest.mark.parametrize("window", WINDOWS)
def test_normal_driving_on_the_bus_breaks_no_rule(tmp_path, lib, window):
    from pyhil.rig.runner import Loop
    from pyhil.rig.scenario import load_scenario

    start, length, soc = WINDOWS[window]
    p = tmp_path / "w.toml"
    p.write_text(f'[cycle]\nname = "ccbc"\nstart_s = {start}\nduration_s = {length}\n'
                 f'[battery]\nsoc_initial_pct = {soc}\ncapacity_Ah = 72\n')
    s = Loop(load_scenario(p), "sim", lib=lib).run(tmp_path / "out").summary
    assert s["engine_on_s"] > 5
    assert s["safety_violations"] == 0, s["safety_first_violations"]
