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
    """The rig's nodes. `transport` None: the in-process controller over the simulated
    bus; otherwise an object with exchange(step, frames) -> replies and statistics()
    (pyhil.canrig: python-can interfaces)."""

    def __init__(self, vcu: Vcu | None, plant: Plant, dbc=None, transport=None) -> None:
        self.db = load_dbc(dbc) if dbc else load_dbc()
        self.vcu, self.plant = vcu, plant
        self.transport = transport
        self.msgs = [self.db.get_message_by_name(n) for n in RIG_MESSAGES]
        self.cycle = {m.frame_id: m.cycle_time for m in self.db.messages}
        self.stats = BusStats(self.db.buses[0].baudrate or 500_000, self.cycle)
        self.names = {m.frame_id: m.name for m in self.db.messages}
        self._counter = {m.frame_id: 0 for m in self.msgs}
        self._id_bytes = {m.frame_id: bytes((m.frame_id & 0xFF, m.frame_id >> 8)) for m in self.msgs}
        self._by_id = {m.frame_id: m for m in self.db.messages}
        self._enc_cache: dict[int, tuple] = {}
        self._dec_cache: dict[int, tuple] = {}
        self.pending = Commands()
        self._acc = [0.0]
        src = self._sources()
        # (message, cycle, id, id bytes, names, values function), in sending order.
        self._plan = [(m, m.cycle_time, m.frame_id, bytes((m.frame_id & 0xFF, m.frame_id >> 8)),
                       src[m.name][0], src[m.name][1]) for m in self.msgs]
        self.modes = (0, 0, 0.0)
        self._k = 0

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

    def step(self, t: float, acc: float, cmd: Commands) -> tuple[int, int, float]:
        """One 10 ms slot. Fills `cmd` with the commands decoded in the previous slot."""
        ms = self._k * 10
        self._k += 1
        block = []
        stats = self.stats
        stats.new_slot(t)
        rows = stats.rows
        enc_cache = self._enc_cache
        counter = self._counter
        self._acc[0] = acc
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
        if self.transport is None:
            rows.extend((t, 0, fid, data) for fid, data in block)
            self.vcu.rx_frames(block)
            tx = self.vcu.task_10ms_batch()
            rows.extend((t, 1, fid, data) for fid, data in tx)
        else:
            tx = self.transport.exchange(self._k - 1, block)
        # Sample and hold: what the plant acts on now is what arrived last slot.
        pend = self.pending
        cmd.tm_trq_Nm, cmd.isg_trq_Nm, cmd.eng_trq_Nm = pend.tm_trq_Nm, pend.isg_trq_Nm, pend.eng_trq_Nm
        cmd.eng_spd_req_rpm, cmd.brk_wheel_Nm = pend.eng_spd_req_rpm, pend.brk_wheel_Nm
        cmd.eng_on, cmd.clutch = pend.eng_on, pend.clutch
        for fid, data in tx:
            if fid not in self._by_id:
                continue
            d = self._decode(fid, data)
            if fid == 0x100:
                pend.tm_trq_Nm = d["tm_trq_req_dNm"]
                pend.isg_trq_Nm = d["isg_trq_req_dNm"]
                pend.eng_trq_Nm = d["eng_trq_req_dNm"]
                pend.eng_on = bool(d["eng_on_req"])
                pend.clutch = bool(d["clutch_req"])
            elif fid == 0x101:
                pend.brk_wheel_Nm = d["brk_fric_req_daNm"]
                pend.eng_spd_req_rpm = d["eng_spd_req_rpm"]
                self.modes = (int(d["energy_mode"]), int(d["work_mode"]), self.modes[2])
            elif fid == 0x300:
                self.modes = (self.modes[0], self.modes[1], d["td_Nm"])
        return self.modes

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
