"""The in-process simulated CAN bus (`--bus sim`), the paper's CANoe case.

The controller runs in this process and takes each slot's frames through its
frame-level API (vcu_rx_frames), runs its 10 ms task and answers with its own frames
(vcu_tx_frames). The bus is error-free; frames are serialised by identifier arbitration
at the DBC's bit rate for the statistics (pyhil.can.busstats).

It is a transport like the python-can one (pyhil.can.transport.CanTransport): the rig's
nodes (pyhil.rig.nodes) call `exchange(step, frames)` each 10 ms slot and get the
controller's replies; controller faults stop, start and reset it.
"""

from __future__ import annotations

from cantools.database.can import Database

from pyhil.can.busstats import BusStats
from pyhil.controller import Vcu

STEP_S = 0.01


class SimBus:
    """The in-process controller on a simulated bus."""

    reads_flags = True  # the controller's fault flags are read every task (not from VCU_Status)

    def __init__(self, vcu: Vcu, db: Database) -> None:
        self.vcu = vcu
        self.names = {m.frame_id: m.name for m in db.messages}
        self.stats = BusStats(db.buses[0].baudrate if db.buses and db.buses[0].baudrate else 500_000,
                              {m.frame_id: m.cycle_time for m in db.messages})
        self.running = True

    def exchange(self, step: int, frames: list[tuple[int, bytes]]) -> list[tuple[int, bytes]]:
        """Slot `step`: the rig's frames to the controller, its task, its frames back."""
        t = step * STEP_S
        stats = self.stats
        stats.new_slot(t)
        rows = stats.rows
        rows.extend((t, 0, fid, data) for fid, data in frames)
        if not self.running:
            return []
        self.vcu.rx_frames(frames)
        tx = self.vcu.task_10ms_batch()
        rows.extend((t, 1, fid, data) for fid, data in tx)
        return tx

    def fault_flags(self) -> int | None:
        """The controller's fault flags after its last task (None while it is stopped)."""
        return self.vcu.last_outputs().fault_flags if self.running else None

    def controller_down(self) -> None:
        """The controller stops: it is no longer called."""
        self.running = False

    def controller_up(self) -> None:
        """The controller starts afresh (vcu_init)."""
        self.vcu.reset()
        self.running = True

    def controller_reset(self) -> None:
        self.controller_up()

    def statistics(self) -> dict:
        return self.stats.result(self.names)

    def close(self) -> str:
        return ""
