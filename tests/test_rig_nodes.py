"""The rig's actuator nodes (command checks and timeout) and a lockstep rig that does
not depend on how fast the machine is."""

from __future__ import annotations

import json
import time
from dataclasses import replace
from pathlib import Path

import pytest

from pyhil.can.dbc import AUXCMD_ID, PTCMD_ID
from pyhil.can.e2e import seal
from pyhil.can.transport import CanRigError, CanTransport, ControllerLostError, VirtualController
from pyhil.plant.params import Params
from pyhil.plant.powertrain import Commands
from pyhil.rig.actuators import ActuatorNodes, CommandRx
from pyhil.rig.cycles import Cycle
from pyhil.rig.runner import Loop
from pyhil.rig.scenario import load_scenario
from pyhil.tools.hil import VOLATILE

ROOT = Path(__file__).resolve().parent.parent
TIMEOUT_MS = Params().rig.command_timeout_ms


def frame(fid: int, counter: int, payload: bytes = bytes(7)) -> bytes:
    return bytes(seal(fid, bytearray(payload + b"\x00"), counter))


PT = {"tm_trq_req_dNm": 500.0, "isg_trq_req_dNm": -100.0, "eng_trq_req_dNm": 300.0, "eng_on_req": 1,
      "clutch_req": 1}
AUX = {"brk_fric_req_daNm": 2000.0, "eng_spd_req_rpm": 1400}


def test_command_frames_are_checked_like_the_controller_checks_its_inputs():
    rx = CommandRx(PTCMD_ID)
    assert rx.accept(frame(PTCMD_ID, 4)), "the first authentic frame"
    assert rx.accept(frame(PTCMD_ID, 5))
    assert not rx.accept(frame(PTCMD_ID, 5)), "a repeated counter"
    assert rx.accept(frame(PTCMD_ID, 8)), "two frames lost: step 3 still in sequence"
    assert not rx.accept(frame(PTCMD_ID, 13)), "a jump of 5"
    assert rx.accept(frame(PTCMD_ID, 14)), "... re-synchronised on that authentic frame"
    bad = bytearray(frame(PTCMD_ID, 15))
    bad[0] ^= 1
    assert not rx.accept(bytes(bad)), "wrong checksum"
    assert not rx.accept(frame(PTCMD_ID, 15)[:7]), "wrong length"
    assert rx.accept(frame(PTCMD_ID, 3), resync=True), "after a timeout any authentic counter"


def test_nodes_zero_torque_after_the_command_timeout_and_hold_the_brake():
    nodes = ActuatorNodes(TIMEOUT_MS)
    cmd = Commands()
    for k in range(10):  # valid commands in slots 0..9
        nodes.apply(k, cmd)
        assert nodes.take_ptcmd(k, frame(PTCMD_ID, k), PT)
        assert nodes.take_auxcmd(k, frame(AUXCMD_ID, k), AUX)
    held = []
    for k in range(10, 20):  # the controller is gone
        nodes.apply(k, cmd)
        held.append((k, cmd.tm_trq_Nm, cmd.eng_on, cmd.brk_wheel_Nm))
    # The last command arrived at the end of slot 9 (t = 100 ms); at the start of slot k it
    # is 10 (k - 10) ms old. Held while younger than the timeout, zero from then on.
    for k, tm, eng_on, brk in held:
        age = 10 * (k - 10)
        if age < TIMEOUT_MS:
            assert (tm, eng_on) == (500.0, True), k
        else:
            assert (tm, eng_on) == (0.0, False), k
            assert cmd.isg_trq_Nm == cmd.eng_trq_Nm == 0.0 and not cmd.clutch
        assert brk == 2000.0, "the chassis node keeps the last brake request"
    nodes.apply(20, cmd)
    assert nodes.take_ptcmd(20, frame(PTCMD_ID, 9), PT), "after the timeout: re-synchronised"
    nodes.apply(21, cmd)
    assert cmd.tm_trq_Nm == 500.0


def test_nodes_ignore_bad_commands():
    nodes = ActuatorNodes(TIMEOUT_MS)
    cmd = Commands()
    nodes.apply(0, cmd)
    assert nodes.take_ptcmd(0, frame(PTCMD_ID, 1), PT)
    nodes.apply(1, cmd)
    bad = bytearray(frame(PTCMD_ID, 2))
    bad[1] ^= 0x40
    assert not nodes.take_ptcmd(1, bytes(bad), {**PT, "tm_trq_req_dNm": 2000.0})
    assert not nodes.take_ptcmd(1, frame(PTCMD_ID, 1), {**PT, "tm_trq_req_dNm": 2000.0}), "frozen counter"
    nodes.apply(2, cmd)
    assert cmd.tm_trq_Nm == 500.0


def scenario(seconds: float):
    sc = load_scenario(ROOT / "scenarios" / "hil_regression.toml")
    keep = sc.cycle.time_s <= seconds
    return replace(sc, cycle=Cycle("head", sc.cycle.time_s[keep], sc.cycle.speed_kmh[keep]))


def test_in_process_controller_stopped_nodes_zero_within_timeout(tmp_path, lib):
    """`sim`: the controller is no longer called (its death in-process)."""
    sc = load_scenario(ROOT / "scenarios" / "faults" / "controller_stop.toml")
    loop = Loop(sc, "sim", lib=lib)
    res = loop.run(tmp_path)
    (v,) = res.summary["fault_verdicts"]
    assert v["checks"]["plant_torque_zero"] == {"pass": True, "latency_ms": 50, "limit_ms": 50.0,
                                               "torque_again_s": None}
    assert loop.plant.tm_trq_Nm == loop.plant.isg_trq_Nm == loop.plant.eng_trq_Nm == 0.0
    # Pulling away, the last brake request was none: the brake stays there, the bus coasts.
    assert loop.plant.brk_Nm == loop.nodes.actuators.held.brk_wheel_Nm == 0.0


def test_virtual_controller_thread_stopped_nodes_zero_within_timeout(tmp_path, lib):
    loop = Loop(scenario(40.0), "virtual:death", lib=lib)

    def stop(step: int) -> list:
        if step == 3600:  # 36 s: pulling away
            loop.transport.node.stop()
        return []

    loop.inject = stop
    with pytest.raises(ControllerLostError, match="node's thread ended"):
        loop.run(tmp_path)
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["complete"] is False and "thread ended" in s["error"]
    lost = s["controller_lost"]
    assert lost["t_s"] == 36.0 and lost["tm_trq_Nm_at_loss"] > 0.0, "pulling away"
    # The last reply came in slot 3599 (t = 36.00 s): the nodes act on zero from 36.05 s.
    assert lost["plant_torque_zero_after_ms"] == lost["command_timeout_ms"] == TIMEOUT_MS
    # The trace runs on past the death, to the nodes' zero torque.
    rows = (tmp_path / "trace.csv").read_text().splitlines()
    last = dict(zip(rows[0].split(","), rows[-1].split(","), strict=True))
    assert float(last["t_s"]) >= 36.05 and float(last["tm_trq_Nm"]) == 0.0
    assert (tmp_path / "frames.log").stat().st_size > 0


class SlowController(VirtualController):
    """Answers some steps only after 0.3 s: a loaded machine (the old rig gave up at 0.1 s)."""

    def run(self) -> None:
        import can

        n = 0
        while self.running:
            msg = self.bus.recv(timeout=0.05)
            if msg is None or msg.is_extended_id or msg.is_error_frame:
                continue
            if msg.arbitration_id == 0x050:
                n += 1
                if n % 150 == 0:
                    time.sleep(0.3)
                for fid, data in self.vcu.task_10ms_batch():
                    self.bus.send(can.Message(arbitration_id=fid, data=data, is_extended_id=False))
            elif msg.arbitration_id not in (0x100, 0x101, 0x300):
                self.vcu.rx_frame(msg.arbitration_id, bytes(msg.data))


def test_lockstep_waits_for_a_slow_controller(tmp_path, lib, monkeypatch):
    sim = Loop(scenario(8.0), "sim", lib=lib).run(tmp_path / "sim").summary
    monkeypatch.setattr("pyhil.can.transport.VirtualController", SlowController)
    slow = Loop(scenario(8.0), "virtual:slow", lib=lib).run(tmp_path / "slow").summary
    assert slow["complete"]
    assert {k: (sim[k], slow.get(k)) for k in sim if k not in VOLATILE and sim[k] != slow.get(k)} == {}


class MuteController(VirtualController):
    def run(self) -> None:
        while self.running:
            self.bus.recv(timeout=0.05)


def test_a_live_silent_controller_is_an_error_after_the_reply_timeout(tmp_path, monkeypatch):
    monkeypatch.setattr("pyhil.can.transport.VirtualController", MuteController)
    t = CanTransport("virtual:mute", tmp_path, reply_timeout_s=0.3)
    try:
        with pytest.raises(CanRigError, match=r"no reply from the controller within 0\.3 s") as exc:
            t.exchange(0, [])
        assert not isinstance(exc.value, ControllerLostError)
    finally:
        t.close()
