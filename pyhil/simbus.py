"""The in-process simulated CAN bus (`--bus sim`), the paper's CANoe case.

Each rig node samples the plant and sends its messages at their DBC cycle times,
encoded by cantools from the DBC (so with the DBC's quantisation) and sealed with the
alive counter and checksum. The controller receives them through its frame-level API,
runs its 10 ms task and answers with its own frames; the plant nodes decode those and
apply them from the next step (one 10 ms period of transport delay, as a periodic
receiver sees it). The bus is error-free: frames are serialised by identifier
arbitration at 500 kbit/s for the statistics.
"""

from __future__ import annotations

from .binding import Vcu
from .busstats import BusStats
from .dbc import load_dbc
from .e2e import crc8_j1850
from .plant.powertrain import Commands, Plant

RIG_MESSAGES = ("DRV_Pedal", "CHS_Speed", "TMC_Status", "TMC_Limits", "ISG_Status", "ISG_Limits",
                "ECU_Status", "BMS_Status", "BMS_Limits")


class SimBus:
    def __init__(self, vcu: Vcu, plant: Plant, dbc=None) -> None:
        self.db = load_dbc(dbc) if dbc else load_dbc()
        self.vcu, self.plant = vcu, plant
        self.msgs = [self.db.get_message_by_name(n) for n in RIG_MESSAGES]
        self.cycle = {m.frame_id: m.cycle_time for m in self.db.messages}
        self.stats = BusStats(self.db.buses[0].baudrate or 500_000, self.cycle)
        self.names = {m.frame_id: m.name for m in self.db.messages}
        self._counter = {m.frame_id: 0 for m in self.msgs}
        self._id_bytes = {m.frame_id: bytes((m.frame_id & 0xFF, m.frame_id >> 8)) for m in self.msgs}
        self._pt = self.db.get_message_by_frame_id(0x100)
        self._aux = self.db.get_message_by_frame_id(0x101)
        self._status = self.db.get_message_by_frame_id(0x300)
        self.pending = Commands()
        self.modes = (0, 0, 0.0)
        self._k = 0

    def _values(self, name: str, acc: float) -> dict[str, float]:
        p = self.plant
        n = p.body.shaft_rpm()
        if name == "DRV_Pedal":
            return {"acc_pedal_pml": max(acc, 0.0) * 100.0, "brk_pedal_pml": max(-acc, 0.0) * 100.0,
                    "charge_event": 0}
        if name == "CHS_Speed":
            return {"veh_spd_c01kmh": p.body.v_mps * 3.6}
        if name == "TMC_Status":
            return {"tm_spd_rpm": n, "tm_trq_act_dNm": p.tm_trq_Nm, "tm_fault": 0}
        if name == "TMC_Limits":
            t = p.tm.max_torque_Nm(n)
            return {"tm_trq_mot_max_dNm": t, "tm_trq_gen_max_dNm": t}
        if name == "ISG_Status":
            return {"isg_spd_rpm": p.eng_spd_rpm, "isg_trq_act_dNm": p.isg_trq_Nm, "isg_fault": 0}
        if name == "ISG_Limits":
            t = p.isg.max_torque_Nm(p.eng_spd_rpm)
            return {"isg_trq_mot_max_dNm": t, "isg_trq_gen_max_dNm": t}
        if name == "ECU_Status":
            return {"eng_spd_rpm": p.eng_spd_rpm, "eng_trq_act_dNm": p.eng_trq_Nm,
                    "eng_running": int(p.eng_trq_Nm > 0.0)}
        if name == "BMS_Status":
            b = p.battery
            v = b.voc(b.soc)
            return {"soc_c01pct": min(max(b.soc * 100.0, 0.0), 100.0), "pack_v_dV": v,
                    "pack_i_dA": max(min(p.batt_W / v, 3276.0), -3276.0)}
        p_dis, p_chg = p.battery.power_limits_W()
        return {"p_dis_max_hW": min(p_dis / 1e3, 6553.0), "p_chg_max_hW": min(p_chg / 1e3, 6553.0),
                "alive_counter": 0, "checksum": 0}

    def step(self, t: float, acc: float, cmd: Commands) -> tuple[int, int, float]:
        """One 10 ms slot. Fills `cmd` with the commands decoded in the previous slot."""
        ms = self._k * 10
        self._k += 1
        rx = self.vcu.rx_frame
        for m in self.msgs:
            if ms % m.cycle_time:
                continue
            fid = m.frame_id
            values = self._values(m.name, acc)
            values["alive_counter"] = c = self._counter[fid]
            values["checksum"] = 0
            self._counter[fid] = (c + 1) & 0x0F
            data = bytearray(m.encode(values, strict=False, padding=False))
            data[-1] = crc8_j1850(self._id_bytes[fid] + bytes(data[:-1]))
            data = bytes(data)
            rx(fid, data)
            self.stats.add(t, 0, fid, data)
        tx = self.vcu.task_10ms()
        # Sample and hold: what the plant acts on now is what arrived last slot.
        cmd.__dict__.update(self.pending.__dict__)
        for fid, data in tx:
            self.stats.add(t, 1, fid, data)
            if fid == 0x100:
                d = self._pt.decode(data, decode_choices=False)
                pend = self.pending
                pend.tm_trq_Nm = d["tm_trq_req_dNm"]
                pend.isg_trq_Nm = d["isg_trq_req_dNm"]
                pend.eng_trq_Nm = d["eng_trq_req_dNm"]
                pend.eng_on = bool(d["eng_on_req"])
                pend.clutch = bool(d["clutch_req"])
            elif fid == 0x101:
                d = self._aux.decode(data, decode_choices=False)
                self.pending.brk_wheel_Nm = d["brk_fric_req_daNm"]
                self.pending.eng_spd_req_rpm = d["eng_spd_req_rpm"]
                self.modes = (int(d["energy_mode"]), int(d["work_mode"]), self.modes[2])
            elif fid == 0x300:
                d = self._status.decode(data, decode_choices=False)
                self.modes = (self.modes[0], self.modes[1], d["td_dNm"])
        return self.modes

    def statistics(self) -> dict:
        return self.stats.result(self.names)
