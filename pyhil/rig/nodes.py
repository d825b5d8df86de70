"""The in-process simulated CAN bus (`--bus sim`), the paper's CANoe case.

Each rig node samples the plant and sends its messages at their DBC cycle times,
encoded by cantools from the DBC (so with the DBC's quantisation) and sealed with the
alive counter and checksum. The controller receives them through its frame-level API,
runs its 10 ms task and answers with its own frames; the plant nodes decode those and
apply them from the next step (one 10 ms period of transport delay, as a periodic
receiver sees it). The bus is error-free: frames are serialised by identifier
arbitration at 500 kbit/s for the statistics.

The same nodes serve the python-can transports (pyhil.canrig). On the way out, a
scenario's faults act on each slot's block of frames (pyhil.faultinject); on the way
back the actuator nodes check the commands and time out (pyhil.nodes); the safety
monitor (pyhil.safety_monitor) judges every task's commands, and with faults the
recorder (pyhil.faultcheck) keeps what their verdicts need.
"""

from __future__ import annotations

from pyhil.can.busstats import BusStats
from pyhil.can.dbc import load_dbc
from pyhil.can.e2e import crc8_j1850
from pyhil.can.transport import ControllerLostError
from pyhil.controller import Vcu
from pyhil.plant.powertrain import Commands, Plant
from pyhil.rig.actuators import AUXCMD_ID, PTCMD_ID, ActuatorNodes
from pyhil.rig.faultcheck import IN_PROCESS, STATUS_FRAME, FaultRecorder, applied_zero
from pyhil.rig.faultinject import (
    CONTROLLER_DOWN,
    CONTROLLER_RESET,
    CONTROLLER_UP,
    RIG_DOWN,
    RIG_UP,
    FaultInjector,
)
from pyhil.rig.faultspec import FaultSpec
from pyhil.rig.safety_monitor import BusView, CommandSample, SafetyLimits, SafetyMonitor

RIG_MESSAGES = ("DRV_Pedal", "CHS_Speed", "TMC_Status", "TMC_Limits", "ISG_Status", "ISG_Limits",
                "ECU_Status", "BMS_Status", "BMS_Limits")
STATUS_ID = 0x300


class SimBus:
    """The rig's nodes. `transport` None: the in-process controller over the simulated
    bus; otherwise an object with exchange(step, frames) -> replies and statistics()
    (pyhil.canrig: python-can interfaces). `faults`: the scenario's [[fault]] tables;
    `command_timeout_ms`: the actuator nodes' (default: params.rig)."""

    def __init__(self, vcu: Vcu | None, plant: Plant, dbc=None, transport=None,
                 faults: tuple[FaultSpec, ...] = (), command_timeout_ms: float | None = None) -> None:
        self.db = load_dbc(dbc) if dbc else load_dbc()
        self.vcu, self.plant = vcu, plant
        self.transport = transport
        self.msgs = [self.db.get_message_by_name(n) for n in RIG_MESSAGES]
        self.cycle = {m.frame_id: m.cycle_time for m in self.db.messages}
        self.stats = BusStats(self.db.buses[0].baudrate or 500_000, self.cycle)
        self.names = {m.frame_id: m.name for m in self.db.messages}
        self._counter = {m.frame_id: 0 for m in self.msgs}
        self._by_id = {m.frame_id: m for m in self.db.messages}
        self._enc_cache: dict[int, tuple] = {}
        self._dec_cache: dict[int, tuple] = {}
        self._acc = [0.0]
        src = self._sources()
        # (message, cycle, id, id bytes, names, values function), in sending order.
        self._plan = [(m, m.cycle_time, m.frame_id, bytes((m.frame_id & 0xFF, m.frame_id >> 8)),
                       src[m.name][0], src[m.name][1]) for m in self.msgs]
        self.modes = (0, 0, 0.0)
        self._k = 0
        timeout = plant.params.rig.command_timeout_ms if command_timeout_ms is None else command_timeout_ms
        self.nodes = ActuatorNodes(timeout)
        self.injector = FaultInjector(faults, self.db) if faults else None
        limits = SafetyLimits.from_calib(vcu.calib if vcu is not None else None,
                                         plant.params.vehicle.final_drive_ratio)
        self.view = BusView(self.db, limits)
        self.monitor = SafetyMonitor(plant, self.view, limits)
        self.recorder = FaultRecorder(faults, IN_PROCESS if transport is None else STATUS_FRAME) if faults else None
        self.controller_running = True
        self.rig_running = True
        self.lost: ControllerLostError | None = None  # the controller died (CAN transports)
        self.lost_zero_ms: float | None = None  # then: how old the last command was when the nodes zeroed
        self.status_flags = 0  # fault flags of the latest VCU_Status

    def _sources(self):
        """Per rig message: the signal names and a function giving their values now."""
        p = self.plant
        body, bat = p.body, p.battery

        def bms_status():
            v = bat.voc_V
            return (min(max(bat.soc * 100.0, 0.0), 100.0), v, max(min(p.batt_W / v, 3276.0), -3276.0))

        def bms_limits():
            p_dis, p_chg = bat.power_limits_W()
            return (min(p_dis / 1e3, 6553.0), min(p_chg / 1e3, 6553.0))

        def tmc_limits():
            t = p.tm.max_torque_Nm(body.shaft_rpm())
            return (t, t)

        def isg_limits():
            t = p.isg.max_torque_Nm(p.eng_spd_rpm)
            return (t, t)

        acc = self._acc
        return {
            "DRV_Pedal": (("acc_pedal_pml", "brk_pedal_pml", "charge_event"),
                          lambda: (acc[0] * 100.0 if acc[0] > 0 else 0.0, -acc[0] * 100.0 if acc[0] < 0 else 0.0, 0)),
            "CHS_Speed": (("veh_spd_c01kmh",), lambda: (body.v_mps * 3.6,)),
            "TMC_Status": (("tm_spd_rpm", "tm_trq_act_dNm", "tm_fault"),
                           lambda: (body.shaft_rpm(), p.tm_trq_Nm, 0)),
            "TMC_Limits": (("tm_trq_mot_max_dNm", "tm_trq_gen_max_dNm"), tmc_limits),
            "ISG_Status": (("isg_spd_rpm", "isg_trq_act_dNm", "isg_fault"),
                           lambda: (p.eng_spd_rpm, p.isg_trq_Nm, 0)),
            "ISG_Limits": (("isg_trq_mot_max_dNm", "isg_trq_gen_max_dNm"), isg_limits),
            "ECU_Status": (("eng_spd_rpm", "eng_trq_act_dNm", "eng_running"),
                           lambda: (p.eng_spd_rpm, p.eng_trq_Nm, int(p.eng_trq_Nm > 0.0))),
            "BMS_Status": (("soc_c01pct", "pack_v_dV", "pack_i_dA"), bms_status),
            "BMS_Limits": (("p_dis_max_hW", "p_chg_max_hW"), bms_limits),
        }

    def _build(self, ms: int) -> list[tuple[int, bytes]]:
        """The frames the rig's nodes send in the slot starting at `ms`."""
        block = []
        enc_cache = self._enc_cache
        counter = self._counter
        for m, cycle, fid, id_bytes, names, values in self._plan:
            if ms % cycle:
                continue
            key = values()
            hit = enc_cache.get(fid)
            if hit is None or hit[0] != key:
                # cantools encodes; identical values reuse the encoding, and each of the
                # 16 counter values its sealed frame.
                sig = dict(zip(names, key, strict=True))
                sig["alive_counter"] = sig["checksum"] = 0
                hit = (key, m.encode(sig, strict=False, padding=False), [None] * 16)
                enc_cache[fid] = hit
            c = counter[fid]
            counter[fid] = (c + 1) & 0x0F
            data = hit[2][c]
            if data is None:
                body = hit[1]
                head = body[:-2] + bytes(((body[-2] & 0x0F) | (c << 4),))
                data = hit[2][c] = head + bytes((crc8_j1850(id_bytes + head),))
            block.append((fid, data))
        return block

    def _event(self, event: str) -> None:
        """A controller or rig fault starting now (pyhil.faultinject)."""
        t = self.transport
        if event == RIG_DOWN:
            self.rig_running = False
            self.nodes.off = True
        elif event == RIG_UP:
            # A new rig process: every alive counter from 0, the nodes without history.
            self.rig_running = True
            self.nodes.off = False
            self.nodes.restart()
            for fid in self._counter:
                self._counter[fid] = 0
        elif event == CONTROLLER_DOWN:
            self.controller_running = False
            if t is not None:
                t.controller_down()
        elif event in (CONTROLLER_UP, CONTROLLER_RESET):
            if t is None:
                self.vcu.reset()  # vcu_init: the in-process controller starts afresh
            else:
                if event == CONTROLLER_RESET:
                    t.controller_down()
                t.controller_up()
            self.controller_running = True
            self.monitor.controller_started()

    def step(self, t: float, acc: float, cmd: Commands) -> tuple[int, int, float]:
        """One 10 ms slot. Fills `cmd` with what the actuator nodes act on in it (the
        commands received in the previous slot, unless timed out)."""
        k = self._k
        self._k += 1
        self._acc[0] = acc
        inj = self.injector
        if inj is not None:
            for event in inj.events(k):
                self._event(event)
        block = self._build(k * 10) if self.rig_running else []
        if inj is not None:
            block = inj.frames(k, block)
        self.view.update(k, block, trusted=inj is None)
        stats = self.stats
        stats.new_slot(t)
        if self.transport is None:
            rows = stats.rows
            rows.extend((t, 0, fid, data) for fid, data in block)
            if self.controller_running:
                self.vcu.rx_frames(block)
                tx = self.vcu.task_10ms_batch()
                rows.extend((t, 1, fid, data) for fid, data in tx)
            else:
                tx = []
        else:
            try:
                tx = self.transport.exchange(k, block)
            except ControllerLostError as exc:  # the rig runs on without it (pyhil.runner)
                self.lost = exc
                self.controller_running = False
                tx = []
        nodes = self.nodes
        nodes.apply(k, cmd)
        if self.lost is not None and self.lost_zero_ms is None and applied_zero(cmd):
            self.lost_zero_ms = nodes.age_ms(k)
        sample = self._take(k, tx)
        self.monitor.check(k, sample)
        rec = self.recorder
        if rec is not None:
            view = self.view
            rec.step(k, sample, cmd, view.pedal_new and view.acc_pml <= self.monitor.lim.deadband_pml)
            if self.transport is None and self.controller_running:
                rec.flags(k, self.vcu.last_outputs().fault_flags)
        return self.modes

    def _take(self, k: int, tx: list[tuple[int, bytes]]) -> CommandSample | None:
        """The controller's frames of slot k: to the nodes, and as the task's commands."""
        nodes = self.nodes
        pt = aux = None
        for fid, data in tx:
            if fid == PTCMD_ID:
                pt = self._decode(fid, data)
                nodes.take_ptcmd(k, data, pt)
            elif fid == AUXCMD_ID:
                aux = self._decode(fid, data)
                if nodes.take_auxcmd(k, data, aux):
                    self.modes = (aux["energy_mode"], aux["work_mode"], self.modes[2])
            elif fid == STATUS_ID:
                d = self._decode(fid, data)
                # The demand: td_dNm (0.1 Nm raw) in this DBC, td_Nm in the safety layer's.
                self.modes = (self.modes[0], self.modes[1], d["td_dNm"] if "td_dNm" in d else d["td_Nm"])
                self.status_flags = d["fault_flags"]
                if self.recorder is not None and self.transport is not None:
                    # Over CAN VCU_Status follows the step's VCU_AuxCmd and is read with
                    # the next step's replies: it tells the state of task k - 1.
                    self.recorder.flags(k - 1, self.status_flags)
        if pt is None:
            return None
        return CommandSample(pt["tm_trq_req_dNm"], pt["isg_trq_req_dNm"], pt["eng_trq_req_dNm"],
                             pt["eng_on_req"] != 0, pt["clutch_req"] != 0,
                             None if aux is None else aux["brk_fric_req_daNm"])

    def fault_flags(self) -> int:
        """The controller's fault flags as the rig knows them now: read from the
        in-process controller, or the latest VCU_Status over CAN."""
        if self.transport is None and self.controller_running:
            return self.vcu.last_outputs().fault_flags
        return self.status_flags

    def _decode(self, fid: int, data: bytes) -> dict:
        """cantools decodes; a payload equal but for counter and checksum reuses it."""
        key = data[:-2] + bytes((data[-2] & 0x0F,))
        hit = self._dec_cache.get(fid)
        if hit is not None and hit[0] == key:
            return hit[1]
        d = self._by_id[fid].decode(data, decode_choices=False)
        self._dec_cache[fid] = (key, d)
        return d

    def statistics(self) -> dict:
        if self.transport is not None:
            return self.transport.statistics()
        return self.stats.result(self.names)
