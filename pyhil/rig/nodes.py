"""The rig's nodes on a bus: what the driver, the chassis, the machines, the engine and
the BMS send, and how the actuator nodes take the controller's commands.

Each sensor node reads the plant (pyhil.rig.io, the one mapping of every bus) and sends
its messages at their DBC cycle times, encoded by cantools from the DBC (so with the
DBC's quantisation) and sealed with the alive counter and checksum. A value outside
its signal's range goes out saturated to it and is counted (`range_errors`, in the
bus statistics and the summary), never silently. The transport carries the slot's
frames to the controller and brings its replies: the in-process simulated bus
(pyhil.can.simbus) or python-can (pyhil.can.transport). The actuator nodes decode the
controller's commands, check them and apply them from the next step (one 10 ms period
of transport delay, as a periodic receiver sees it; pyhil.rig.actuators).

On the way out, a scenario's faults act on each slot's block of frames
(pyhil.rig.faultinject); the safety monitor (pyhil.rig.safety_monitor) judges every
task's commands, and with faults the recorder (pyhil.rig.faultcheck) keeps what their
verdicts need.
"""

from __future__ import annotations

from collections import Counter

from cantools.database.can import Database

from pyhil.can.codec import IntelPacker, SignalRanges
from pyhil.can.dbc import AUXCMD_ID, PTCMD_ID, STATUS_ID
from pyhil.can.e2e import crc8_j1850
from pyhil.can.transport import ControllerLostError
from pyhil.plant.powertrain import Commands, Plant
from pyhil.rig.actuators import ActuatorNodes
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
from pyhil.rig.io import SENSOR_FRAMES, Readings, read_sensors, sensor_values
from pyhil.rig.safety_monitor import BusView, CommandSample, SafetyLimits, SafetyMonitor

RIG_MESSAGES = tuple(SENSOR_FRAMES)


class RigNodes:
    """The rig's nodes over `transport`: an object with exchange(step, frames) ->
    replies, statistics(), controller_down/up/reset() and fault_flags() (None when the
    flags come from VCU_Status), and `reads_flags` (the flags are read every task).
    `faults`: the scenario's [[fault]] tables; `calib`: the controller's calibration
    (the safety monitor's thresholds); `command_timeout_ms`: the actuator nodes'
    (default: params.rig)."""

    def __init__(self, plant: Plant, transport, db: Database, faults: tuple[FaultSpec, ...] = (),
                 calib=None, command_timeout_ms: float | None = None) -> None:
        self.db = db
        self.plant = plant
        self.transport = transport
        self.readings = Readings()
        self.msgs = [self.db.get_message_by_name(n) for n in RIG_MESSAGES]
        self._counter = {m.frame_id: 0 for m in self.msgs}
        self._by_id = {m.frame_id: m for m in self.db.messages}
        self._enc_cache: dict[int, tuple] = {}
        self._dec_cache: dict[int, tuple] = {}
        self.range_errors: Counter[str] = Counter()  # "message.signal" -> frames sent saturated
        # (message, cycle, id, id bytes, signal names, values function, ranges), in sending order.
        self._plan = []
        for m in self.msgs:
            names = tuple(s for s, _ in SENSOR_FRAMES[m.name])
            packer = IntelPacker.for_message(m, names)
            self._plan.append((m, m.cycle_time, m.frame_id, bytes((m.frame_id & 0xFF, m.frame_id >> 8)), names,
                               sensor_values(m.name), SignalRanges(m, names), packer))
        self.modes = (0, 0, 0.0)
        self._k = 0
        timeout = plant.params.rig.command_timeout_ms if command_timeout_ms is None else command_timeout_ms
        self.actuators = ActuatorNodes(timeout)
        self.injector = FaultInjector(faults, self.db) if faults else None
        limits = SafetyLimits.from_calib(calib, plant.params.vehicle.final_drive_ratio)
        self.view = BusView(self.db, limits)
        self.monitor = SafetyMonitor(plant, self.view, limits)
        self.recorder = FaultRecorder(faults, IN_PROCESS if transport.reads_flags else STATUS_FRAME) if faults else None
        self.controller_running = True
        self.rig_running = True
        self.lost: ControllerLostError | None = None  # the controller died (CAN transports)
        self.lost_zero_ms: float | None = None  # then: how old the last command was when the nodes zeroed
        self.status_flags = 0  # fault flags of the latest VCU_Status

    def _build(self, ms: int) -> list[tuple[int, bytes]]:
        """The frames the rig's nodes send in the slot starting at `ms`."""
        block = []
        enc_cache = self._enc_cache
        counter = self._counter
        r = self.readings
        for m, cycle, fid, id_bytes, names, values, ranges, packer in self._plan:
            if ms % cycle:
                continue
            key = values(r)
            hit = enc_cache.get(fid)
            if hit is None or hit[0] != key:
                # Identical values reuse the encoding, and each of the 16 counter values
                # its sealed frame.
                checked, bad = ranges.check(key, "saturate")
                if packer is not None:
                    body = packer.pack(checked)
                else:
                    sig = dict(zip(names, checked, strict=True))
                    sig["alive_counter"] = sig["checksum"] = 0
                    body = m.encode(sig, strict=False, padding=False)
                hit = (key, body, [None] * 16, bad)
                enc_cache[fid] = hit
            for name in hit[3]:
                self.range_errors[f"{m.name}.{name}"] += 1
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
        """A controller or rig fault starting now (pyhil.rig.faultinject)."""
        t = self.transport
        if event == RIG_DOWN:
            self.rig_running = False
            self.actuators.off = True
        elif event == RIG_UP:
            # A new rig process: every alive counter from 0, the nodes without history.
            self.rig_running = True
            self.actuators.off = False
            self.actuators.restart()
            for fid in self._counter:
                self._counter[fid] = 0
        elif event == CONTROLLER_DOWN:
            self.controller_running = False
            t.controller_down()
        elif event in (CONTROLLER_UP, CONTROLLER_RESET):
            if event == CONTROLLER_RESET:
                t.controller_reset()
            else:
                t.controller_up()
            self.controller_running = True
            self.monitor.controller_started()

    def step(self, t: float, acc: float, cmd: Commands) -> tuple[int, int, float]:
        """One 10 ms slot. Fills `cmd` with what the actuator nodes act on in it (the
        commands received in the previous slot, unless timed out)."""
        k = self._k
        self._k += 1
        inj = self.injector
        if inj is not None:
            for event in inj.events(k):
                self._event(event)
        if self.rig_running:
            read_sensors(self.plant, acc, self.readings)
            block = self._build(k * 10)
        else:
            block = []
        if inj is not None:
            block = inj.frames(k, block)
        self.view.update(k, block, trusted=inj is None)
        transport = self.transport
        try:
            tx = transport.exchange(k, block)
        except ControllerLostError as exc:  # the rig runs on without it (pyhil.rig.runner)
            self.lost = exc
            self.controller_running = False
            tx = []
        nodes = self.actuators
        nodes.apply(k, cmd)
        if self.lost is not None and self.lost_zero_ms is None and applied_zero(cmd):
            self.lost_zero_ms = nodes.age_ms(k)
        sample = self._take(k, tx)
        self.monitor.check(k, sample)
        rec = self.recorder
        if rec is not None:
            view = self.view
            rec.step(k, sample, cmd, view.pedal_new and view.acc_pml <= self.monitor.lim.deadband_pml)
            if transport.reads_flags:
                flags = transport.fault_flags()
                if flags is not None:
                    rec.flags(k, flags)
        return self.modes

    def _take(self, k: int, tx: list[tuple[int, bytes]]) -> CommandSample | None:
        """The controller's frames of slot k: to the nodes, and as the task's commands."""
        nodes = self.actuators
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
                if self.recorder is not None and not self.transport.reads_flags:
                    # Over CAN VCU_Status follows the step's VCU_AuxCmd and is read with
                    # the next step's replies: it tells the state of task k - 1.
                    self.recorder.flags(k - 1, self.status_flags)
        if pt is None:
            return None
        return CommandSample(pt["tm_trq_req_dNm"], pt["isg_trq_req_dNm"], pt["eng_trq_req_dNm"],
                             pt["eng_on_req"] != 0, pt["clutch_req"] != 0,
                             None if aux is None else aux["brk_fric_req_daNm"])

    def fault_flags(self) -> int:
        """The controller's fault flags as the bus shows them now: the latest VCU_Status
        (100 ms), on every bus alike, so a sim trace and a SocketCAN trace agree line for
        line (the fault checks read the in-process flags every task where they can)."""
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
        """The transport's bus statistics, with the values sent saturated."""
        out = self.transport.statistics()
        out["range_errors"] = sum(self.range_errors.values())
        out["range_errors_by_signal"] = dict(sorted(self.range_errors.items()))
        return out
