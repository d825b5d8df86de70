"""The rig on a real CAN interface through python-can (`--bus INTERFACE:CHANNEL[@BITRATE]`).

`socketcan:vcan0` (or `socketcan:can0` with a USB adapter) starts the controller
program `build/host/vcu --clock lockstep` on the same interface, unless `attach` is
set (a controller already running, or on real hardware). Any other python-can
interface works the same way (`slcan:/dev/ttyACM0@500000`, `pcan:PCAN_USBBUS1`, ...)
with a controller attached to that bus. `virtual:NAME` is python-can's in-process
virtual bus: the controller then runs in-process as a node on it (`VirtualController`),
which tests this whole path without any CAN hardware or kernel support.

Lockstep: for each 10 ms step the rig sends its due frames, then RIG_Sync (with the
step number); the controller runs its task and answers; the rig waits for the
controller's VCU_AuxCmd before the plant moves on (VCU_Status, every tenth step, follows
it and is read with the next step's replies). Every frame the rig sends and every frame
it receives (the controller's, any other node's, error frames) goes into the bus
statistics and the logs (BLF and candump format), stamped with the simulated time of
its step. SocketCAN is driven directly (pyhil.can.ports.RawSocketCan: one system call
per batch of frames); every other interface through python-can.

Nothing here depends on how fast the machine is: the rig waits for a reply as long as
`reply_timeout_s` (10 s), in short receive slices, and between slices asks the
controller's process (or node thread) whether it is still there. A dead controller is
so noticed within about one slice, a slow one is simply waited for. The controller
program is started and then waited for until it reports on stderr that it runs.
"""

from __future__ import annotations

import contextlib
import errno
import os
import select
import subprocess
import threading
import time
from pathlib import Path

import can

from pyhil.can.busstats import BusStats
from pyhil.can.dbc import AUXCMD_ID, STATUS_ID, SYNC_ID, VCU_IDS, load_dbc
from pyhil.can.framelog import FrameLog, FrameLogError
from pyhil.can.ports import PythonCanPort, RawSocketCan
from pyhil.controller import Vcu
from pyhil.errors import UserError
from pyhil.resources import program

REPLY_TIMEOUT_S = 10.0  # how long a live controller may take to answer one step (or to start)
STEP_NS = 10_000_000  # one lockstep step in the logs' nanoseconds
POLL_S = 0.01  # receive slice; the controller's process is checked between slices


class CanRigError(UserError):
    """The bus or the controller failed; the message says what and what to do."""

    def __init__(self, message: str) -> None:
        super().__init__(message)
        self.t_monotonic = time.monotonic()  # when it was noticed


class ControllerLostError(CanRigError):
    """The controller's process exited (or its node thread ended) during a run."""


def vcu_program() -> Path:
    """The controller program of the host build (pyhil.resources: the build directory)."""
    return program("vcu")


def start_controller(iface: str, clock: str, timeout_s: float = REPLY_TIMEOUT_S) -> subprocess.Popen:
    """Start `vcu --iface IFACE --clock CLOCK` and wait until it is on the bus: it prints
    one line on stderr once its socket is bound. Its stop report comes at exit
    (`proc.communicate()`, bytes)."""
    exe = vcu_program()
    if not exe.is_file():
        raise CanRigError(f"{exe}: controller program not built; run `make build`")
    proc = subprocess.Popen([str(exe), "--iface", iface, "--clock", clock], stderr=subprocess.PIPE)
    if clock == "lockstep":
        _yield_to_rig(proc.pid)
    fd = proc.stderr.fileno()
    line = b""
    deadline = time.monotonic() + timeout_s
    while b"\n" not in line:
        if proc.poll() is not None:
            rest = proc.stderr.read() or b""
            text = (line + rest).decode(errors="replace").strip()
            raise CanRigError(f"the controller program exited at start (code {proc.returncode}): {text}")
        if time.monotonic() > deadline:
            proc.kill()
            proc.wait()
            raise CanRigError(f"the controller program did not report running within {timeout_s:g} s")
        ready, _, _ = select.select([fd], [], [], POLL_S)
        if ready:
            chunk = os.read(fd, 4096)
            if not chunk:
                time.sleep(POLL_S)  # stderr closed: its exit follows
            line += chunk
    return proc


def _yield_to_rig(pid: int) -> None:
    """In lockstep the controller runs only while the rig waits for it; at a lower
    priority it does not preempt the rig at each frame the rig sends (woken by the
    first, it would read them one by one: under emulation that cost a quarter of the
    lockstep's time). Nice 10, not 19: against other busy processes of the machine it
    still gets a tenth of a core, not 1.5 %. Results do not depend on it; a refusal
    changes only the speed."""
    with contextlib.suppress(OSError):
        os.setpriority(os.PRIO_PROCESS, pid, min(19, os.getpriority(os.PRIO_PROCESS, 0) + 10))


def interface_names() -> list[str]:
    """The interface names python-can knows (its own and its plugins')."""
    from can.interfaces import VALID_INTERFACES

    return sorted(VALID_INTERFACES)


def parse_bus(spec: str) -> tuple[str, str, int]:
    """'interface:channel[@bitrate]' as python-can takes them; bitrate default 500k.
    An interface python-can does not know is refused here, before anything is opened."""
    if ":" not in spec:
        raise CanRigError(f"bus {spec!r}: expected ideal, sim or INTERFACE:CHANNEL[@BITRATE]")
    interface, rest = spec.split(":", 1)
    channel, _, rate = rest.partition("@")
    if not interface or not channel:
        raise CanRigError(f"bus {spec!r}: expected INTERFACE:CHANNEL[@BITRATE], e.g. socketcan:vcan0")
    if interface not in interface_names():
        raise CanRigError(f"bus {spec!r}: no python-can interface {interface!r}; valid interfaces: "
                          f"{', '.join(interface_names())}")
    try:
        bitrate = int(rate) if rate else 500_000
    except ValueError:
        raise CanRigError(f"bus {spec!r}: bitrate {rate!r} is not a number") from None
    if not 10_000 <= bitrate <= 1_000_000:  # classic CAN; the bus load divides by it
        raise CanRigError(f"bus {spec!r}: bitrate {bitrate} outside classic CAN's 10000 to 1000000 bit/s")
    return interface, channel, bitrate


def open_bus(interface: str, channel: str, bitrate: int, **kw) -> can.BusABC:
    try:
        if interface in ("socketcan", "virtual"):
            return can.Bus(interface=interface, channel=channel, **kw)
        return can.Bus(interface=interface, channel=channel, bitrate=bitrate, **kw)
    except (can.CanError, OSError, ValueError, ImportError) as exc:
        hint = socketcan_hint(channel, exc) if interface == "socketcan" else ""
        raise CanRigError(f"cannot open {interface}:{channel}: {exc}{hint}") from None


def socketcan_hint(channel: str, exc: BaseException) -> str:
    """What to do when a SocketCAN channel does not open."""
    errno_ = getattr(exc, "errno", None)
    if errno_ is None and isinstance(exc.__context__, OSError):
        errno_ = exc.__context__.errno  # python-can wraps the OSError
    if errno_ == errno.EAFNOSUPPORT or "Address family not supported" in str(exc):
        return (" (this kernel has no SocketCAN: as root, `modprobe can-raw vcan` if it has the modules; "
                "else `make hil` runs the vcan suite scenarios/hil and the HIL checks in a QEMU VM "
                "with its own vcan0, docs/hil.md)")
    return (f" (does {channel} exist and is it up? as root: `ip link add {channel} type vcan; "
            f"ip link set up {channel}`)")


class VirtualController(threading.Thread):
    """The controller core as a node on a python-can bus, in this process (tests)."""

    def __init__(self, bus: can.BusABC) -> None:
        super().__init__(daemon=True)
        self.bus, self.vcu = bus, Vcu()
        self.running = True

    def stop(self) -> None:
        """End the thread (it finishes the frame in hand) and close its bus."""
        self.running = False
        self.join()
        self.bus.shutdown()

    def run(self) -> None:
        while self.running:
            msg = self.bus.recv(timeout=0.05)
            if msg is None or msg.is_extended_id or msg.is_error_frame:
                continue
            if msg.arbitration_id == SYNC_ID:
                for fid, data in self.vcu.task_10ms_batch():
                    self.bus.send(can.Message(arbitration_id=fid, data=data, is_extended_id=False))
            elif msg.arbitration_id not in VCU_IDS:
                self.vcu.rx_frame(msg.arbitration_id, bytes(msg.data))


class CanTransport:
    """The rig's side of a CAN bus in lockstep with one controller.

    `reply_timeout_s`: how long to wait for a live controller's answer to one step;
    `inject(step)`: extra frames to send each step (fault tests)."""

    def __init__(self, spec: str, out_dir: Path, attach: bool = False, inject=None,
                 reply_timeout_s: float = REPLY_TIMEOUT_S) -> None:
        self.interface, self.channel, self.bitrate = parse_bus(spec)
        self.reply_timeout_s = reply_timeout_s
        self.attach = attach
        self.down = False  # the controller is stopped (a fault, or it died): no replies awaited
        self.db = load_dbc()
        self.names = {m.frame_id: m.name for m in self.db.messages}
        self.stats = BusStats(self.bitrate, {m.frame_id: m.cycle_time for m in self.db.messages})
        self.proc: subprocess.Popen | None = None
        self.node: VirtualController | None = None
        self.inject = inject  # optional callable(step) -> frames to add (fault tests)
        self.port: RawSocketCan | PythonCanPort | None = None
        self.log: FrameLog | None = None
        self.log_paths: list[Path] = []
        self._held: list = []  # frames that came after this step's VCU_AuxCmd: the next step's
        self._status: list = []  # this step's VCU_Status: the nodes read it with the next step's replies
        self._step = 0
        self.replies_seen = 0
        try:
            self.port = self._open_port()
            if self.interface == "virtual":
                self._start_node()
            elif self.interface == "socketcan" and not attach:
                self.proc = start_controller(self.channel, "lockstep", self.reply_timeout_s)
        except BaseException:
            self.close()  # what was opened or started, before the error goes on
            raise
        # Connected: only now the frame logs (a failed open leaves no files). Log times:
        # the run's start on the wall clock (ms) plus simulated time, so a BLF header
        # carries a real date and frame times stay those of the lockstep.
        out_dir.mkdir(parents=True, exist_ok=True)
        self.log = FrameLog(out_dir, self.channel, int(time.time() * 1000) / 1000)
        self.log_paths = self.log.paths

    def _open_port(self) -> RawSocketCan | PythonCanPort:
        if self.interface == "socketcan":
            try:
                return RawSocketCan(self.channel, wake_ids=(AUXCMD_ID,))
            except OSError as exc:
                raise CanRigError(
                    f"cannot open socketcan:{self.channel}: {exc}{socketcan_hint(self.channel, exc)}"
                ) from None
        return PythonCanPort(open_bus(self.interface, self.channel, self.bitrate))

    def _start_node(self) -> None:
        self.node = VirtualController(open_bus("virtual", self.channel, self.bitrate, receive_own_messages=False))
        self.node.start()

    def _controller_dead(self) -> str | None:
        if self.proc is not None and self.proc.poll() is not None:
            return f"the controller process exited (code {self.proc.returncode})"
        if self.node is not None and not self.node.is_alive():
            return "the controller node's thread ended"
        return None

    def controller_down(self) -> None:
        """Stop the controller (a fault): the process is killed (SIGKILL, as a crash or
        a power loss would), the virtual node's thread ended. Steps go on without replies."""
        if self.node is not None:
            self.node.stop()
            self.node = None
        elif self.proc is not None:
            self.proc.kill()
            self.proc.communicate()
            self.proc = None
        elif not self.down:
            raise CanRigError(f"{self.interface}:{self.channel}: controller faults need a controller the rig "
                              "starts itself (socketcan without --attach, or virtual)")
        self.down = True

    reads_flags = False  # the controller's flags come in VCU_Status

    def fault_flags(self) -> None:
        """Over CAN the flags come in VCU_Status only (the rig's nodes decode it)."""
        return None

    def controller_reset(self) -> None:
        """A controller reset: stopped and started afresh."""
        self.controller_down()
        self.controller_up()

    def controller_up(self) -> None:
        """Start a fresh controller (vcu_init): a new process, or a new virtual node."""
        if self.interface == "virtual":
            self._start_node()
        else:
            self.proc = start_controller(self.channel, "lockstep", self.reply_timeout_s)
        self.down = False

    def _note(self, step: int, order: int, frames: list, rx: bool) -> None:
        """Statistics and logs for frames of `step`: the rig's (order 0, up to RIG_Sync;
        (identifier, payload) tuples) or received ones (order 1, what followed; with
        the error flag)."""
        if rx:
            data = [f for f in frames if not f[2]]
            self.stats.error_frames += len(frames) - len(data)
        else:
            data = frames
        self.stats.add_many(step * 0.01, order, data)
        if self.log is not None:
            self.log.add(step * STEP_NS, frames, rx)

    def exchange(self, step: int, frames: list[tuple[int, bytes]]) -> list[tuple[int, bytes]]:
        self._step = step
        if self.inject is not None:
            frames = frames + list(self.inject(step))
        out = [*frames, (SYNC_ID, (step & 0xFFFF).to_bytes(2, "little"))]
        try:
            self.port.send_many(out)
        except (can.CanError, OSError) as exc:
            raise CanRigError(f"send on {self.interface}:{self.channel} failed: {exc}") from None
        self._note(step, 0, out, rx=False)
        replies: list[tuple[int, bytes]] = []
        if self.down:
            self._take(step, self._receive(0.0), replies)
            return []
        replies += self._status
        self._status = []
        held, self._held = self._held, []
        if self._take(step, held, replies, note=False):
            self.replies_seen += len(replies)
            return replies
        deadline = time.monotonic() + self.reply_timeout_s
        next_check = 0.0
        woken = not self.port.has_wake
        while True:
            # Short slices; between them the controller's process is asked whether it is
            # still there. Only a live controller silent for reply_timeout_s is an error.
            # Until its VCU_AuxCmd came the rig sleeps on the wake socket; then it reads
            # the frames (and waits on the frame socket for any still being delivered).
            if not woken:
                woken = self.port.wait_wake(POLL_S)
                got = self._receive(0.0) if woken else []
            else:
                got = self._receive(POLL_S)
            now = time.monotonic()
            if not got or now >= next_check:
                why = self._controller_dead()
                if why is not None:
                    self.down = True
                    raise ControllerLostError(f"step {step}: {why}; frame log and trace kept so far")
                if now >= deadline:
                    raise CanRigError(f"step {step}: no reply from the controller within {self.reply_timeout_s:g} s "
                                      f"although it runs (is it on {self.interface}:{self.channel}, in lockstep?)")
                next_check = now + POLL_S
            if self._take(step, got, replies):
                break
        self.replies_seen += len(replies)
        return replies

    def _receive(self, timeout: float) -> list:
        try:
            return self.port.recv_all(timeout)
        except (can.CanError, OSError) as exc:
            raise CanRigError(f"receive on {self.interface}:{self.channel} failed: {exc}") from None

    def _take(self, step: int, frames: list, replies: list[tuple[int, bytes]], note: bool = True) -> bool:
        """File received frames under `step` (logs and statistics; `note` False: held
        frames, filed when they came), the controller's in `replies` up to its
        VCU_AuxCmd; True once that came. VCU_Status reaches the nodes one step later, as
        on the simulated bus, however the frames batch and in whichever order they come
        (in lockstep the controller sends VCU_AuxCmd last, so that a step's frames are
        all on the bus when the rig goes on); it is logged under the step that sent it."""
        if note:
            self._note(step, 1, frames, rx=True)
        for i, (fid, data, error) in enumerate(frames):
            if not error and fid in VCU_IDS:
                if fid == STATUS_ID and note and not self.down:
                    self._status.append((fid, data))
                    continue
                replies.append((fid, data))
                if fid == AUXCMD_ID and not self.down:
                    self._held = list(frames[i + 1:])
                    return True
        return False

    def statistics(self) -> dict:
        out = self.stats.result(self.names)
        out["log_files"] = [str(p) for p in self.log_paths]
        return out

    def close(self) -> str:
        """Stop everything; returns the controller's last words (its stop report)."""
        report = b""
        if self.node is not None:
            self.node.stop()
        if self.proc is not None:
            if self.proc.poll() is None:
                self.proc.terminate()
            try:
                _, report = self.proc.communicate(timeout=self.reply_timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.communicate()
        if self.port is not None:
            with contextlib.suppress(CanRigError):
                self._take(self._step, self._receive(0.0), [])
            self.port.shutdown()
        if self.log is not None:
            try:
                self.log.close()
            except FrameLogError as exc:
                raise CanRigError(str(exc)) from None
        return (report or b"").decode(errors="replace").strip()
