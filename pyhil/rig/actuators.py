"""The rig's actuator nodes: how the drive-motor (TMC), ISG and engine (ECU) controllers
and the chassis node take the controller's commands.

Each node checks every command frame as a real E2E receiver does (pyhil/e2e.py): the
DBC length, the CRC-8 SAE J1850 checksum and an alive counter that advanced by 1 to
3. The first authentic frame, at start or after a timeout, re-synchronises the counter
and is accepted; an authentic frame out of sequence re-synchronises it but is not used.

Command timeout: like real inverters and engine controllers, when no valid VCU_PtCmd
has arrived for `command_timeout_ms` (params.RigNodes, default 50 ms = 5 cycles), the
TMC, ISG and ECU zero their torque, the engine stops and the clutch opens, until the
next valid command. The chassis node has no view of the driver's brake pedal (only the
controller has), so it keeps applying the last friction-brake request of a valid
VCU_AuxCmd, without a timeout: a lost controller leaves the brake where it was rather
than releasing it.

Time: frames received in slot k are due at the end of that slot; the plant acts on
them from slot k + 1 (sample and hold). A command is `age_ms` old at the start of a
slot; at age >= timeout the nodes act on zero.
"""

from __future__ import annotations

from pyhil.can.dbc import AUXCMD_ID, PTCMD_ID
from pyhil.can.e2e import crc8_j1850
from pyhil.plant.powertrain import Commands
from pyhil.rig.io import actuate_frame

COMMAND_DLC = 8
STEP_MS = 10


class CommandRx:
    """E2E check of one protected command frame at a receiving node."""

    def __init__(self, frame_id: int, dlc: int = COMMAND_DLC, max_step: int = 3) -> None:
        self.frame_id, self.dlc, self.max_step = frame_id, dlc, max_step
        # The checksum covers the identifier first: its CRC register after those two bytes.
        self._crc_id = crc8_j1850(bytes((frame_id & 0xFF, frame_id >> 8))) ^ 0xFF
        self.last_counter: int | None = None

    def accept(self, data: bytes, resync: bool = False) -> bool:
        """True when the frame may be used. `resync`: the node has timed out, so the
        first authentic frame is taken whatever its counter."""
        if len(data) != self.dlc or data[-1] != crc8_j1850(data[:-1], self._crc_id):
            return False
        counter = data[-2] >> 4
        last, self.last_counter = self.last_counter, counter
        return last is None or resync or 1 <= ((counter - last) & 0x0F) <= self.max_step

    def reset(self) -> None:
        self.last_counter = None


class ActuatorNodes:
    """TMC, ISG, ECU and chassis: the commands the plant acts on, with the timeout."""

    def __init__(self, command_timeout_ms: float) -> None:
        self.timeout_ms = command_timeout_ms
        self.pt = CommandRx(PTCMD_ID)
        self.aux = CommandRx(AUXCMD_ID)
        self.held = Commands()  # the last valid commands
        self._pt_slot: int | None = None  # slot in which the last valid VCU_PtCmd arrived
        self._aux_slot: int | None = None  # and VCU_AuxCmd
        self.timed_out = True  # nothing received yet: no torque
        self.off = False  # the rig's nodes are restarting: no torque, nothing taken

    def age_ms(self, k: int, slot: int | None = -1) -> float:
        """How old the last valid VCU_PtCmd (or the frame of `slot`) is at the start of slot k."""
        slot = self._pt_slot if slot == -1 else slot
        return float("inf") if slot is None else (k - slot - 1) * STEP_MS

    def apply(self, k: int, cmd: Commands) -> None:
        """Fill `cmd` with what the nodes act on during slot k."""
        held = self.held
        self.timed_out = self.off or self.age_ms(k) >= self.timeout_ms
        if self.timed_out:
            cmd.tm_trq_Nm = cmd.isg_trq_Nm = cmd.eng_trq_Nm = 0.0
            cmd.eng_spd_req_rpm = 0.0
            cmd.eng_on = cmd.clutch = False
        else:
            cmd.tm_trq_Nm, cmd.isg_trq_Nm, cmd.eng_trq_Nm = held.tm_trq_Nm, held.isg_trq_Nm, held.eng_trq_Nm
            cmd.eng_spd_req_rpm = held.eng_spd_req_rpm
            cmd.eng_on, cmd.clutch = held.eng_on, held.clutch
        cmd.brk_wheel_Nm = held.brk_wheel_Nm  # held, no timeout (see the module's text)

    @property
    def last_ptcmd_slot(self) -> int | None:
        return self._pt_slot

    def take_ptcmd(self, k: int, data: bytes, d: dict) -> bool:
        """A VCU_PtCmd seen in slot k, `d` its decoded signals. True if taken."""
        if self.off or not self.pt.accept(data, resync=self.timed_out):
            return False
        actuate_frame("VCU_PtCmd", d, self.held)
        self._pt_slot = k
        return True

    def take_auxcmd(self, k: int, data: bytes, d: dict) -> bool:
        """A VCU_AuxCmd seen in slot k, `d` its decoded signals. True if taken."""
        resync = self.age_ms(k, self._aux_slot) >= self.timeout_ms
        if self.off or not self.aux.accept(data, resync=resync):
            return False
        self._aux_slot = k
        actuate_frame("VCU_AuxCmd", d, self.held)
        return True

    def restart(self) -> None:
        """The nodes boot again: no command history, no torque until a valid command."""
        self.pt.reset()
        self.aux.reset()
        self._pt_slot = self._aux_slot = None
        brake = self.held.brk_wheel_Nm
        self.held = Commands(brk_wheel_Nm=brake)
