"""The rig on python-can: its virtual interface end to end, bad input, the vcu program.
(The SocketCAN path against the real vcu program runs in `make hil`.)"""

from __future__ import annotations

import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import can
import cantools
import pytest

from pyhil.can.dbc import SYNC_ID, load_dbc
from pyhil.can.transport import CanRigError, VirtualController, parse_bus, vcu_program
from pyhil.rig.cycles import Cycle
from pyhil.rig.nodes import RIG_MESSAGES
from pyhil.rig.runner import Loop
from pyhil.rig.scenario import load_scenario
from pyhil.tools.hil import VOLATILE, garbage

ROOT = Path(__file__).resolve().parent.parent
RIG_IDS = [load_dbc().get_message_by_name(n).frame_id for n in RIG_MESSAGES]
FROM_VCU = {m.frame_id for m in load_dbc().messages if m.senders == ["VCU"]}


def scenario(seconds: float = 25.0):
    sc = load_scenario(ROOT / "scenarios" / "hil_regression.toml")
    keep = sc.cycle.time_s <= seconds
    return replace(sc, cycle=Cycle("head", sc.cycle.time_s[keep], sc.cycle.speed_kmh[keep]))


def same(a: dict, b: dict) -> dict:
    return {k: (a[k], b.get(k)) for k in a if k not in VOLATILE and a[k] != b.get(k)}


@pytest.fixture(scope="module")
def sim_run(tmp_path_factory, lib):
    d = tmp_path_factory.mktemp("sim")
    return Loop(scenario(), "sim", lib=lib).run(d).summary


def test_virtual_bus_agrees_with_sim_and_logs_frames(tmp_path, sim_run, lib):
    res = Loop(scenario(), "virtual:t1", lib=lib).run(tmp_path)
    assert same(sim_run, res.summary) == {}, "the python-can path gives the in-process sim's run"
    assert res.summary["mode_switches"], "the regression crosses an energy-mode switch"
    b = res.bus_stats
    assert b["frames_per_s_avg"] == pytest.approx(1020, abs=1), "13 messages plus RIG_Sync"
    db = cantools.database.load_file(str(ROOT / "pyhil" / "can" / "phsb.dbc"))
    t_run = time.time()
    for log in ("frames.log", "frames.blf"):
        msgs = list(can.LogReader(str(tmp_path / log)))
        assert len(msgs) == b["frames"]
        decoded = db.decode_message(msgs[50].arbitration_id, bytes(msgs[50].data))
        assert decoded, f"{log} decodes against the DBC"
        # Direction as the rig sees it: its own frames Tx, the controller's Rx.
        assert {m.arbitration_id for m in msgs if m.is_rx} == FROM_VCU, log
        assert {m.arbitration_id for m in msgs if not m.is_rx} == {SYNC_ID} | set(RIG_IDS), log
        # Times: the run's start on the wall clock plus the lockstep's simulated time.
        t0 = msgs[0].timestamp
        assert t_run - 3600 < t0 <= t_run, f"{log}: a real date, not 1970"
        assert msgs[-1].timestamp - t0 == pytest.approx(res.summary["sim_s"], abs=0.011), log
    with can.BLFReader(str(tmp_path / "frames.blf")) as r:
        assert r.start_timestamp is not None and t_run - 3600 < r.start_timestamp <= r.stop_timestamp


def test_injected_garbage_does_not_disturb_the_controller(tmp_path, sim_run, lib, monkeypatch):
    nodes: list[VirtualController] = []
    orig = VirtualController.__init__

    def keep(self, bus):
        orig(self, bus)
        nodes.append(self)

    monkeypatch.setattr(VirtualController, "__init__", keep)
    res = Loop(scenario(), "virtual:t2", lib=lib, inject=garbage()).run(tmp_path)
    assert same(sim_run, res.summary) == {}, "commands unchanged by unknown, short and corrupt frames"
    stats = nodes[0].vcu.rx_stats()
    assert stats["unknown_id"] > 0 and stats["bad_length"] > 0 and stats["bad_e2e"] > 0


def test_lockstep_runs_are_deterministic(tmp_path, lib):
    a = Loop(scenario(8.0), "virtual:t3", lib=lib).run(tmp_path / "a").summary
    b = Loop(scenario(8.0), "virtual:t4", lib=lib).run(tmp_path / "b").summary
    assert same(a, b) == {}


@pytest.mark.parametrize("spec, ok", [("socketcan:vcan0", ("socketcan", "vcan0", 500000)),
                                      ("slcan:/dev/ttyACM0@250000", ("slcan", "/dev/ttyACM0", 250000)),
                                      ("vcan0", None), ("x:", None), ("pcan:PCAN_USBBUS1@fast", None),
                                      ("virtual:x@0", None), ("virtual:x@-5", None), ("virtual:x@5000000", None)])
def test_parse_bus(spec, ok):
    if ok is None:
        with pytest.raises(CanRigError):
            parse_bus(spec)
    else:
        assert parse_bus(spec) == ok


def test_missing_interface_is_a_clear_error(tmp_path):
    r = subprocess.run([sys.executable, "-m", "pyhil", "run", str(ROOT / "scenarios" / "hil_regression.toml"),
                        "--bus", "socketcan:nosuchcan0", "--out", str(tmp_path), "--quiet"],
                       capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "nosuchcan0" in r.stderr


def test_vcu_program_options():
    assert subprocess.run([str(vcu_program()), "--help"], capture_output=True).returncode == 0
    r = subprocess.run([str(vcu_program()), "--clock", "sometimes", "--iface", "vcan0"], capture_output=True, text=True)
    assert r.returncode == 2 and "usage" in r.stderr
    r = subprocess.run([str(vcu_program()), "--iface", "nosuchcan0", "--clock", "lockstep"], capture_output=True, text=True)
    assert r.returncode == 3 and "no CAN interface 'nosuchcan0'" in r.stderr


class _Port:
    """A port whose receive hands out scripted batches, one per call."""

    has_wake = False

    def __init__(self, batches):
        self.batches = list(batches)
        self.sent = []

    def send_many(self, frames):
        self.sent.append(frames)

    def recv_all(self, timeout):
        return self.batches.pop(0) if self.batches else []

    def wait_wake(self, timeout):
        return True


@pytest.mark.parametrize("status_first", [False, True])
def test_frames_after_the_auxcmd_are_logged_under_the_step_that_sent_them(tmp_path, status_first):
    """VCU_Status followed VCU_AuxCmd; when it came in the same batch it was held for the
    next step's replies and logged one step late (10 ms off in frames.blf/.log). In
    lockstep the controller now sends VCU_AuxCmd last (status_first): Status still
    reaches the nodes one step later, as on the simulated bus."""
    from pyhil.can.busstats import BusStats
    from pyhil.can.dbc import AUXCMD_ID, PTCMD_ID, STATUS_ID
    from pyhil.can.transport import CanTransport

    class Log:
        def __init__(self):
            self.rows = []

        def add(self, t_ns, frames, rx):
            self.rows += [(t_ns, f[0], rx) for f in frames]

    t = CanTransport.__new__(CanTransport)
    t.inject, t.down, t._held, t._status, t._step, t.replies_seen = None, False, [], [], 0, 0
    t.reply_timeout_s, t.proc, t.node = 10.0, None, None
    t.stats, t.log = BusStats(500_000, {}), Log()
    step0 = [(PTCMD_ID, bytes(8), False), (AUXCMD_ID, bytes(8), False), (STATUS_ID, bytes(8), False)]
    if status_first:
        step0 = [step0[0], step0[2], step0[1]]
    step1 = [(PTCMD_ID, bytes(8), False), (AUXCMD_ID, bytes(8), False)]
    t.port = _Port([step0, step1])
    assert [f for f, _ in t.exchange(0, [])] == [PTCMD_ID, AUXCMD_ID]
    assert [f for f, _ in t.exchange(1, [])] == [STATUS_ID, PTCMD_ID, AUXCMD_ID], "Status reaches the nodes next step"
    got = [(ns, fid) for ns, fid, rx in t.log.rows if rx]
    assert (0, STATUS_ID) in got and (10_000_000, STATUS_ID) not in got, "logged when it came"
    assert sorted(got) == [(0, PTCMD_ID), (0, AUXCMD_ID), (0, STATUS_ID), (10_000_000, PTCMD_ID),
                           (10_000_000, AUXCMD_ID)], "every frame once"
