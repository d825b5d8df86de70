"""The frame-level bench the fault and safety tests drive: every input frame each 10 ms
(20 ms ones every other), with ideal actuators and an ideal engine speed sensor."""

from __future__ import annotations

from pyhil.can.codec import FrameCodec
from pyhil.controller import Vcu
from pyhil.plant.params import Vehicle

VEH = Vehicle()


class Bench:
    """The controller fed with every input frame each 10 ms (20 ms ones every other)."""

    def __init__(self, lib, soc=50.0, v=50.0, acc=30.0, brk=0.0) -> None:
        self.vcu = Vcu(lib)
        self.codec = FrameCodec(out_of_range="allow")  # broken sensors on purpose
        self.t_ms = 0
        self.drop: set[str] = set()
        self.override: dict[str, dict[str, float]] = {}
        self.corrupt: set[str] = set()
        self.freeze_counter: set[str] = set()
        self.loop: dict[str, int] = {}  # message -> L: a stuck sender replaying its last L frames
        self.sent: dict[str, list[bytes]] = {}
        self.set(soc=soc, v=v, acc=0.0, brk=brk)
        # Key on with the accelerator released (the safety layer asks it). A sender's
        # first frame is only its counter's reference: the 20 ms ones count from
        # their second, at 20 ms.
        self.step(3)
        self.set(acc=acc)

    def set(self, soc=None, v=None, acc=None, brk=None, tm_fault=0) -> None:
        s = getattr(self, "state", {"soc": 50.0, "v": 50.0, "acc": 0.0, "brk": 0.0})
        for k, val in (("soc", soc), ("v", v), ("acc", acc), ("brk", brk)):
            if val is not None:
                s[k] = val
        s["tm_fault"] = tm_fault
        self.state = s

    def frames(self):
        s = self.state
        last = self.vcu.last_outputs()
        n = VEH.shaft_rpm_from_kmh(s["v"])
        fast = {
            "DRV_Pedal": {"acc_pedal_pml": s["acc"], "brk_pedal_pml": s["brk"]},
            "CHS_Speed": {"veh_spd_c01kmh": s["v"]},
            # Ideal actuators: each machine reports the torque it was last commanded.
            "TMC_Status": {"tm_spd_rpm": round(n), "tm_fault": s["tm_fault"], "tm_trq_act_dNm": last.tm_trq_Nm},
            "ISG_Status": {"isg_trq_act_dNm": last.isg_trq_Nm},
            "ECU_Status": {"eng_spd_rpm": self.engine_rpm(n, last), "eng_trq_act_dNm": last.eng_trq_Nm},
        }
        slow = {
            "TMC_Limits": {"tm_trq_mot_max_dNm": 2500, "tm_trq_gen_max_dNm": 2500},
            "ISG_Limits": {"isg_trq_mot_max_dNm": 1000, "isg_trq_gen_max_dNm": 1000},
            "BMS_Status": {"soc_c01pct": s["soc"], "pack_v_dV": 330},
            "BMS_Limits": {"p_dis_max_hW": 150, "p_chg_max_hW": 100},
        }
        out = dict(fast)
        if self.t_ms % 20 == 0:
            out.update(slow)
        return out

    @staticmethod
    def engine_rpm(shaft_rpm: float, last) -> float:
        """An ideal engine: on the shaft when clutched, at the APU set-point when running
        on its own, else stopped."""
        if last.clutch_closed:
            return round(shaft_rpm)
        return last.eng_spd_req_rpm if last.eng_on else 0

    def step(self, n: int = 1):
        sent = []
        for _ in range(n):
            for name, sig in self.frames().items():
                sig = {**sig, **self.override.get(name, {})}
                counter = 7 if name in self.freeze_counter else None
                fid, data = self.codec.encode(name, sig, counter=counter)
                if name in self.drop:
                    continue  # lost on the bus: the sender's counter has moved on all the same
                if name in self.corrupt:
                    data = bytes([data[0] ^ 0x01]) + data[1:]
                history = self.sent.setdefault(name, [])
                if name in self.loop:
                    data = history[-self.loop[name]]  # the oldest of the loop goes round again
                history.append(data)
                del history[:-16]
                self.vcu.rx_frame(fid, data)
            sent = self.vcu.task_10ms()
            self.t_ms += 10
        return self.decode(sent)

    def decode(self, frames):
        out = {}
        for fid, data in frames:
            out.update(self.codec.decode(fid, data))
        out["faults"] = self.vcu.last_outputs().fault_flags
        out["last"] = self.vcu.last_outputs()
        return out
