"""An independent safety monitor: the safety layer's rules R1-R7 (numbered as in
docs/safety.md), checked in Python against the rig's truth, whatever the controller
believes.

It shares no code with the controller. Every 10 ms task it sees
- what the bus delivered to the controller (`BusView`): which rig frames a correct
  receiver accepts (the documented E2E rules: DBC length, CRC-8, alive counter step
  1..3; a sender's first authentic frame after a silence past its timeout, and after
  the controller's start, is only the counter's reference), the pedals of the
  last accepted DRV_Pedal frame, whether each source is fresh. That is what any
  correct controller can know: a brake pressed while the pedal frames are lost cannot
  be obeyed, so the pedals are those the driver's node last got through;
- the plant's true state: signed shaft speed, engine speed, the machines' torque
  curves, the engine's full load, the battery's power limits;
- the controller's commands of that task (decoded from its VCU_PtCmd / VCU_AuxCmd).

Rules (ids in the verdicts; tolerances cover the frames' quantisation and a 20 ms
old limits frame, nothing more):
- R1_brake: brake pedal above the deadband: no positive drive-motor torque, and with
  the clutch closed no positive engine + ISG torque, in the same task.
- R2_friction: with the brake pressed the friction request is at least the pedal's
  demand (pedal x brk_trq_max at the shaft) minus the regeneration commanded.
- R3_regen_direction: negative drive-motor torque only while rolling forward.
- R4_clutch_speed: the clutch closes (open -> closed) only at a shaft speed >= the
  engine's minimum speed (eng_spd_min_rpm, 1200 rpm).
- R4_engine_speed: engine torque only with a fresh ECU frame, the engine at >= its
  minimum speed and, with the clutch closed, the shaft too.
- R5_accelerator_range: after an accelerator reading above 100 % no positive drive
  torque until a reading in range shows it released.
- R5_driver_release: after the controller's start or restart, after the drive motor
  (TMC_Status, or its fault bit), the BMS or the pedal frames were lost, and after both
  pedals were pressed: no positive drive torque until, with those sources back, a
  pedal frame shows the accelerator released. (Loss counts from the documented
  timeout plus one 10 ms task of grace.)
- R6_tm_limit / R6_isg_limit: machine torque within its torque curve at the true
  speed; zero while its limits frame is lost.
- R6_engine_limit: engine torque in [0, full load].
- R7_battery_power: machine power within the battery's limits less (discharge) or plus
  (charge) the auxiliary load; zero allowance while BMS_Limits is lost. Mechanical
  power is bounded by electrical power when motoring; when charging the controller's
  documented 90 % machine efficiency is used.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from cantools.database.can import Database

from pyhil.can.e2e import frame_checksum

TOL_NM = 0.05  # commands come in 0.1 Nm steps: "zero" is zero
CURVE_TOL = 0.01  # relative, and 1 Nm, on the torque curves (limits frame up to 20 ms old)
SPEED_TOL = 0.02  # relative, on the engine's minimum speed
MAX_VIOLATIONS_LISTED = 20
WATCHED = ("DRV_Pedal", "TMC_Status", "TMC_Limits", "ISG_Limits", "BMS_Status", "BMS_Limits")


@dataclass(frozen=True)
class SafetyLimits:
    """The spec's thresholds, from the calibration the run uses."""

    deadband_pml: int = 5
    both_pml: int = 50
    acc_max_pml: int = 1000
    brk_trq_max_Nm: float = 6700.0
    eng_spd_min_rpm: float = 1200.0
    aux_W: float = 3000.0
    eta_charge: float = 0.9
    final_drive: float = 5.33
    rx_timeout_cycles: int = 3
    max_counter_step: int = 3

    @classmethod
    def from_calib(cls, calib, final_drive: float) -> SafetyLimits:
        def get(name: str, default):
            return getattr(calib, name, default) if calib is not None else default

        return cls(
            deadband_pml=int(get("pedal_deadband_pml", 5)),
            both_pml=int(get("pedal_both_pml", 50)),
            brk_trq_max_Nm=float(get("brk_trq_max_Nm", 6700)),
            eng_spd_min_rpm=float(get("eng_spd_min_rpm", 1200)),
            aux_W=float(get("aux_pwr_hW", 30)) * 100.0,
            eta_charge=float(get("eta_elec_pct", 90)) / 100.0 or 0.9,
            final_drive=final_drive,
            rx_timeout_cycles=int(get("rx_timeout_cycles", 3)),
            max_counter_step=int(get("e2e_max_counter_step", 3)),
        )


@dataclass
class CommandSample:
    """One task's commands, physical (torques at each shaft, brake at the wheels)."""

    tm_Nm: float
    isg_Nm: float
    eng_Nm: float
    eng_on: bool
    clutch: bool
    brk_wheel_Nm: float | None  # None: no VCU_AuxCmd this task


class BusView:
    """What a correct receiver gets from the rig's frames, slot by slot."""

    def __init__(self, db: Database, limits: SafetyLimits) -> None:
        self.limits = limits
        msgs = [m for m in db.messages if any(s not in ("VCU", "RIG") for s in m.senders)]
        self.ids = {m.name: m.frame_id for m in msgs}
        self.dlc = {m.frame_id: m.length for m in msgs}
        self.timeout_ms = {m.frame_id: m.cycle_time * limits.rx_timeout_cycles for m in msgs}
        self._second_slot = {m.frame_id: m.cycle_time // 10 for m in msgs}  # the slot of a message's second frame
        self.last_ok: dict[int, int] = {}  # slot of the last accepted frame
        self.last_auth: dict[int, int] = {}  # slot of the last authentic frame
        self.counter: dict[int, int] = {}
        self.need: dict[int, int] = {}  # frames in sequence still needed before one is taken
        self.pedal_id = self.ids["DRV_Pedal"]
        self.tmc_id = self.ids["TMC_Status"]
        self.bms_id = self.ids["BMS_Status"]
        self.tm_lim_id, self.isg_lim_id = self.ids["TMC_Limits"], self.ids["ISG_Limits"]
        self.bms_lim_id = self.ids["BMS_Limits"]
        ped = db.get_message_by_name("DRV_Pedal")
        self._acc = self._bits(ped.get_signal_by_name("acc_pedal_pml"))
        self._brk = self._bits(ped.get_signal_by_name("brk_pedal_pml"))
        self._tm_fault = self._bits(db.get_message_by_name("TMC_Status").get_signal_by_name("tm_fault"))
        # Sources the rules ask about, lost after their timeout plus one task of grace.
        self._lost_ms = {self.ids[n]: self.timeout_ms[self.ids[n]] + 10.0 for n in WATCHED}
        self.lost_by_id: dict[int, bool] = dict.fromkeys(self._lost_ms, True)  # by identifier
        self._ecu_id = self.ids["ECU_Status"]
        self.ecu_fresh = False
        self.acc_pml = 0
        self.brk_pml = 0
        self.pedal_new = False  # an accepted pedal frame in this slot
        self.tm_fault = 0
        self.k = 0

    @staticmethod
    def _bits(sig) -> tuple[int, int]:
        return sig.start, (1 << sig.length) - 1

    def age_ms(self, fid: int, k: int | None = None) -> float:
        """As the controller counts it: 10 ms at the task of the frame's slot."""
        last = self.last_ok.get(fid)
        return math.inf if last is None else 10.0 * ((self.k if k is None else k) - last + 1)

    def lost(self, name: str) -> bool:
        """No accepted frame for the documented timeout plus one task (WATCHED only)."""
        return self.lost_by_id[self.ids[name]]

    def receiver_reset(self) -> None:
        """The controller started afresh: it has no frame, no counter (it takes each
        sender's next frame as its reference)."""
        for d in (self.last_ok, self.last_auth, self.counter, self.need):
            d.clear()
        self.lost_by_id = dict.fromkeys(self.lost_by_id, True)
        self.ecu_fresh = False
        self.acc_pml = self.brk_pml = self.tm_fault = 0  # no pedal frame yet: released, as it holds

    def update(self, k: int, block: list[tuple[int, bytes]], trusted: bool) -> None:
        """The frames delivered in slot k. `trusted`: nothing can touch them (a run
        without injected faults: every frame valid and on time), so only the pedals
        are read, from slot 1 on (slot 0's frames are the counters' references)."""
        self.k = k
        self.pedal_new = False
        if trusted and k == 0:
            return
        if trusted:
            for fid, data in block:
                if fid == self.pedal_id:
                    v = int.from_bytes(data, "little")
                    self.acc_pml = (v >> self._acc[0]) & self._acc[1]
                    self.brk_pml = (v >> self._brk[0]) & self._brk[1]
                    self.pedal_new = True
                    break
            # Every message is sent in slot 0 and on time after it: each is taken from
            # its second frame, slot 1 for the 10 ms ones, slot 2 for the 20 ms ones.
            if k <= 2:
                for fid in self.lost_by_id:
                    if k >= self._second_slot[fid]:
                        self.lost_by_id[fid] = False
                self.ecu_fresh = True
            return
        last_ok = self.last_ok
        for fid, data in block:
            if fid not in self.dlc or not self._accept(k, fid, data):
                continue
            last_ok[fid] = k
            if fid == self.pedal_id:
                v = int.from_bytes(data, "little")
                self.acc_pml = (v >> self._acc[0]) & self._acc[1]
                self.brk_pml = (v >> self._brk[0]) & self._brk[1]
                self.pedal_new = True
            elif fid == self.tmc_id:
                self.tm_fault = (int.from_bytes(data, "little") >> self._tm_fault[0]) & self._tm_fault[1]
        self._states()

    def _states(self) -> None:
        """Per slot, once: which sources a correct controller has lost, or has fresh."""
        k, last_ok = self.k, self.last_ok
        lost = self.lost_by_id
        for fid, limit in self._lost_ms.items():
            last = last_ok.get(fid)
            lost[fid] = last is None or 10 * (k - last + 1) > limit
        ecu = last_ok.get(self._ecu_id)
        self.ecu_fresh = ecu is not None and 10 * (k - ecu + 1) <= self.timeout_ms[self._ecu_id]

    def direct(self, k: int, acc_pml: int, brk_pml: int) -> None:
        """The ideal bus: every signal reaches the controller, these pedals."""
        self.k = k
        for fid in self.dlc:
            self.last_ok[fid] = k
        self.acc_pml, self.brk_pml, self.pedal_new = acc_pml, brk_pml, True
        self._states()

    def _accept(self, k: int, fid: int, data: bytes) -> bool:
        if len(data) != self.dlc[fid] or data[-1] != frame_checksum(fid, data):
            return False
        c = data[-2] >> 4
        auth = self.last_auth.get(fid)
        self.last_auth[fid] = k
        if auth is None or 10 * (k - auth) > self.timeout_ms[fid]:
            self.counter[fid], self.need[fid] = c, 1  # silent: the new sequence's reference
            return False
        step = (c - self.counter[fid]) & 0x0F
        if step == 0 or step > 8:
            return False  # repeated or older
        self.counter[fid] = c
        if step > self.limits.max_counter_step:
            self.need[fid] = 16 - self.limits.max_counter_step  # ahead: re-synchronised
            return False
        self.need[fid] = max(0, self.need.get(fid, 0) - 1)
        return self.need[fid] == 0


@dataclass
class Verdicts:
    """Violations: tasks per rule; the first episodes (a rule broken in consecutive
    tasks is one episode) with the first task's numbers."""

    counts: dict[str, int] = field(default_factory=dict)
    episodes: list[list] = field(default_factory=list)  # [rule, first k, last k, text]
    steps: list[int] = field(default_factory=list)  # tasks with any violation
    _open: dict[str, list] = field(default_factory=dict)

    @property
    def total(self) -> int:
        return sum(self.counts.values())

    def add(self, k: int, rule: str, text: str) -> None:
        self.counts[rule] = self.counts.get(rule, 0) + 1
        ep = self._open.get(rule)
        if ep is not None and ep[2] == k - 1:
            ep[2] = k
        elif ep is not None and ep[2] == k:
            pass
        else:
            ep = [rule, k, k, text]
            self._open[rule] = ep
            if len(self.episodes) < MAX_VIOLATIONS_LISTED:
                self.episodes.append(ep)
        if not self.steps or self.steps[-1] != k:
            self.steps.append(k)

    def summary(self) -> dict:
        first = []
        for rule, k0, k1, text in self.episodes:
            span = f"t={k0 * 0.01:.2f} s" if k0 == k1 else f"t={k0 * 0.01:.2f}-{k1 * 0.01:.2f} s ({k1 - k0 + 1} tasks)"
            first.append(f"{span} {rule}: {text}")
        return {"safety_violations": self.total, "safety_violations_by_rule": dict(sorted(self.counts.items())),
                "safety_first_violations": first}


class SafetyMonitor:
    """Checks each task's commands (`check`) against the rules; `verdicts` collects."""

    def __init__(self, plant, view: BusView, limits: SafetyLimits) -> None:
        self.plant, self.view, self.lim = plant, view, limits
        self.verdicts = Verdicts()
        # Below the lowest point of a torque curve (the curves fall with speed: the
        # top speed's point) the curve need not be looked up.
        self._tm_floor = min(plant.tm.max_torque_Nm(n) for n in _speeds(plant.tm.n_max_rpm))
        self._isg_floor = min(plant.isg.max_torque_Nm(n) for n in _speeds(plant.isg.n_max_rpm))
        self._prev_clutch = False
        self._acc_range = False
        self._release: set[str] = {"controller start"}  # R5: why drive torque waits for a release

    def controller_started(self) -> None:
        """The controller was (re)initialised: drive torque waits for a release."""
        self.view.receiver_reset()
        self._release.add("controller start")
        self._prev_clutch = False

    def _fail(self, k: int, rule: str, text: str) -> None:
        self.verdicts.add(k, rule, text)

    def _update_latches(self) -> None:
        view, lim = self.view, self.lim
        lost = view.lost_by_id
        now = None
        if lost[view.tmc_id] or view.tm_fault:
            now = "drive motor lost or faulted"
        elif lost[view.bms_id]:
            now = "BMS lost"
        elif lost[view.pedal_id]:
            now = "pedal lost"
        fresh_pedal = view.pedal_new
        acc = view.acc_pml
        if fresh_pedal and acc > lim.both_pml and view.brk_pml > lim.both_pml:
            now = "both pedals"
        causes = self._release
        if now is not None:
            causes.add(now)
        elif causes and fresh_pedal and acc <= lim.deadband_pml:
            causes.clear()
        if fresh_pedal:
            if acc > lim.acc_max_pml:
                self._acc_range = True
            elif acc <= lim.deadband_pml:
                self._acc_range = False

    def check(self, k: int, c: CommandSample | None) -> None:
        """Task k: the view is updated with slot k's frames; `c` its commands (None:
        the controller sent none, e.g. while it is down)."""
        self._update_latches()
        if c is None:
            return
        p, view, lim = self.plant, self.view, self.lim
        shaft = p.body.shaft_rpm()
        n_eng = p.eng_spd_rpm
        tm, isg, eng, clutch = c.tm_Nm, c.isg_Nm, c.eng_Nm, c.clutch
        drive = tm > TOL_NM or (clutch and eng + isg > TOL_NM)
        brk = view.brk_pml
        if brk > lim.deadband_pml:
            if drive:
                self._fail(k, "R1_brake", f"{_drive(c)} with the brake at {brk / 10:.1f} %")
            if c.brk_wheel_Nm is not None:
                need = (min(brk, 1000) / 1000.0 * lim.brk_trq_max_Nm - max(0.0, -tm)) * lim.final_drive
                if c.brk_wheel_Nm < need * 0.98 - 20.0:
                    self._fail(k, "R2_friction", f"friction {c.brk_wheel_Nm:.0f} Nm < {need:.0f} Nm "
                               f"(brake {brk / 10:.1f} %, regen {max(0.0, -tm):.0f} Nm)")
        if tm < -TOL_NM and shaft <= 0.0:
            self._fail(k, "R3_regen_direction", f"tm {tm:.1f} Nm at shaft {shaft:.0f} rpm")
        n_min = lim.eng_spd_min_rpm * (1.0 - SPEED_TOL)
        if clutch and not self._prev_clutch and shaft < n_min:
            self._fail(k, "R4_clutch_speed", f"clutch closes at shaft {shaft:.0f} rpm")
        self._prev_clutch = clutch
        if eng > TOL_NM:
            if not view.ecu_fresh:
                self._fail(k, "R4_engine_speed", f"eng {eng:.1f} Nm without a fresh ECU frame")
            elif n_eng < n_min or (clutch and shaft < n_min):
                self._fail(k, "R4_engine_speed", f"eng {eng:.1f} Nm at engine {n_eng:.0f} rpm, shaft {shaft:.0f} rpm")
        if drive:
            if self._acc_range:
                self._fail(k, "R5_accelerator_range", f"{_drive(c)} after an accelerator reading above 100 %")
            if self._release:
                self._fail(k, "R5_driver_release", f"{_drive(c)} before the accelerator was released "
                           f"({', '.join(sorted(self._release))})")
        self._limits(k, c, shaft, n_eng, n_min)

    def _limits(self, k: int, c: CommandSample, shaft: float, n_eng: float, n_min: float) -> None:
        p, view, lim = self.plant, self.view, self.lim
        lost = view.lost_by_id
        tm, isg, eng = c.tm_Nm, c.isg_Nm, c.eng_Nm
        a = abs(tm)
        if a > TOL_NM and (lost[view.tm_lim_id] or a > self._tm_floor):
            tm_max = 0.0 if lost[view.tm_lim_id] else p.tm.max_torque_Nm(shaft) * (1 + CURVE_TOL) + 1.0
            if a > tm_max + TOL_NM:
                self._fail(k, "R6_tm_limit", f"tm {tm:.1f} Nm beyond {tm_max:.1f} Nm at {shaft:.0f} rpm")
        a = abs(isg)
        if a > TOL_NM and (lost[view.isg_lim_id] or a > self._isg_floor):
            isg_max = 0.0 if lost[view.isg_lim_id] else p.isg.max_torque_Nm(n_eng) * (1 + CURVE_TOL) + 1.0
            if a > isg_max + TOL_NM:
                self._fail(k, "R6_isg_limit", f"isg {isg:.1f} Nm beyond {isg_max:.1f} Nm at {n_eng:.0f} rpm")
        if eng < -TOL_NM:
            self._fail(k, "R6_engine_limit", f"eng {eng:.1f} Nm negative")
        elif eng > TOL_NM and n_eng >= n_min:
            full = p.engine.full_load_Nm(n_eng) * (1 + CURVE_TOL) + 1.0
            if eng > full:
                self._fail(k, "R6_engine_limit", f"eng {eng:.1f} Nm above full load {full:.1f} Nm at {n_eng:.0f} rpm")
        if tm == 0.0 and isg == 0.0:
            return
        p_dis, p_chg = (0.0, 0.0) if lost[view.bms_lim_id] else p.battery.power_limits_W()
        mech = (tm * shaft + isg * n_eng) * (math.pi / 30.0)
        if mech > max(0.0, p_dis - lim.aux_W) * 1.02 + 1000.0:
            self._fail(k, "R7_battery_power", f"machines draw >= {mech / 1e3:.1f} kW, limit {p_dis / 1e3:.1f} kW "
                       f"less {lim.aux_W / 1e3:.1f} kW auxiliaries")
        elif -mech > (p_chg + lim.aux_W) / lim.eta_charge * 1.02 + 1000.0:
            self._fail(k, "R7_battery_power", f"machines charge {-mech / 1e3:.1f} kW (shaft), limit "
                       f"{p_chg / 1e3:.1f} kW plus {lim.aux_W / 1e3:.1f} kW auxiliaries")


def _speeds(n_max: float) -> list[float]:
    return [n_max * i / 400.0 for i in range(401)]


def _drive(c: CommandSample) -> str:
    return f"tm {c.tm_Nm:.1f} Nm" + (f", eng+isg {c.eng_Nm + c.isg_Nm:.1f} Nm (clutch closed)" if c.clutch else "")
