"""One test per row of docs/faults.md, through the frame-level API: what is detected,
how fast, and the reaction seen in the frames the controller sends."""

from __future__ import annotations

import pytest
from bench import VEH, Bench

from pyhil.can.codec import FrameCodec
from pyhil.controller import EnergyMode, Fault, Vcu, WorkMode


@pytest.fixture
def bench(lib):
    b = Bench(lib)
    b.step(30)  # healthy, CD, 50 km/h, clutch closed
    return b


def test_healthy_baseline(bench):
    o = bench.step()
    assert o["faults"] == 0
    assert o["energy_mode"] == EnergyMode.CD and o["clutch_req"] == 1
    assert o["eng_trq_req_dNm"] > 0


def test_startup_without_frames_is_safe(lib):
    vcu = Vcu(lib)
    vcu.task_10ms()
    o = vcu.last_outputs()
    assert o.work_mode == WorkMode.SAFE and o.fault_flags & Fault.SAFE_STOP
    assert o.tm_trq_Nm == o.eng_trq_Nm == o.isg_trq_Nm == 0


def test_pedal_timeout_releases_accelerator_holds_brake(bench):
    bench.set(acc=0, brk=10)
    bench.step(20)
    bench.drop.add("DRV_Pedal")
    o = bench.step(2)  # two frames missed: within the 3-cycle timeout
    assert not o["faults"] & Fault.PEDAL_LOST
    o = bench.step(1)  # the third missed: lost, 30 ms after the frame was due
    assert o["faults"] & Fault.PEDAL_LOST
    assert o["last"].td_Nm == pytest.approx(-0.10 * 6700, abs=1), "brake held at its last value"
    bench.set(acc=50, brk=0)
    bench.drop.clear()
    o = bench.step(1)
    assert o["faults"] & Fault.PEDAL_LOST, "the first frame after a silence is the counter's reference"
    o = bench.step(1)
    assert not o["faults"] & Fault.PEDAL_LOST, "recovers on the next frame in sequence"


def test_pedal_loss_while_driving_gives_no_drive_torque(bench):
    bench.drop.add("DRV_Pedal")
    o = bench.step(60)
    assert o["last"].td_Nm == 0 and o["tm_trq_req_dNm"] <= 0 and o["eng_trq_req_dNm"] == 0


@pytest.mark.parametrize("fault", ["corrupt", "freeze_counter"])
def test_bad_checksum_or_counter(bench, fault):
    getattr(bench, fault).add("DRV_Pedal")
    o = bench.step(2)
    assert not o["faults"] & Fault.PEDAL_LOST, "two bad frames are tolerated"
    o = bench.step(1)
    assert o["faults"] & Fault.PEDAL_LOST, "three consecutive bad frames: source lost"
    assert bench.vcu.rx_stats()["bad_e2e"] >= 3


@pytest.mark.parametrize("loop", [1, 2, 3, 4, 8, 9, 12, 13])
def test_a_stuck_sender_replaying_its_last_frames_loses_its_source(bench, loop):
    """A drive motor controller stuck re-sending its last `loop` frames (two mailboxes
    going round: counters 5, 6, 5, 6...; its speed and torque frozen): each frame is
    authentic, but a loop of up to 13 frames steps out of sequence once a turn. The
    source is lost within the timeout plus the fault frames and stays lost however long
    the loop goes on (it was valid 3 tasks in 4 before: a frame out of sequence
    re-synchronised the counter, and the next one was taken as fresh)."""
    bench.loop["TMC_Status"] = loop
    lost = []
    for _ in range(300):  # 3 s
        lost.append(bool(bench.step()["faults"] & Fault.TM_LOST))
    assert lost.index(True) <= 4, "lost within 40 ms (the 3-cycle timeout, or 3 bad frames)"
    assert all(lost[lost.index(True) :]), "never fresh again while the loop goes on"
    assert bench.step()["tm_trq_req_dNm"] == 0


def test_a_loop_of_14_frames_looks_like_lost_frames(bench):
    """The limit of a 4-bit counter stepping by up to 3: a loop of 14 frames advances it
    by 1 (13 times) and 3 (once a turn), like a sender that loses two frames in 14. It
    passes (docs/faults.md says so); the content checks (speed plausibility, torque
    monitoring) are what is left against it."""
    bench.loop["TMC_Status"] = 14
    assert not any(bench.step()["faults"] & Fault.TM_LOST for _ in range(100))


@pytest.mark.parametrize(
    ("msg", "every_tasks"),
    [(m, 4) for m in ("DRV_Pedal", "CHS_Speed", "TMC_Status", "ISG_Status", "ECU_Status")]
    + [(m, 7) for m in ("TMC_Limits", "ISG_Limits", "BMS_Status", "BMS_Limits")],
)
def test_a_frozen_sender_repeating_slower_than_its_timeout_is_never_taken(lib, msg, every_tasks):
    """One authentic frame sent again and again, each time after a silence longer than
    the timeout (3 cycles: 40 ms on a 10 ms message, 70 ms on a 20 ms one): a frozen
    sender, or one that boots, sends its first frame and dies. Each repeat starts a new
    sequence, and a new sequence's first frame is only the counter's reference; the
    source is never valid (all 100 frames were taken before)."""
    vcu, codec = Vcu(lib), FrameCodec()
    frame = codec.encode(msg, {}, counter=7)
    taken = 0
    for k in range(100 * every_tasks):
        if k % every_tasks == 0:
            taken += vcu.rx_frames([frame])
        vcu.task_10ms()
    assert taken == 0


def test_an_overrun_is_no_silence_of_the_senders(lib):
    """A controller overrun (vcu_tick_missed) ages the sources but is no silence of a
    sender: the frames that queued during it are judged by their counter. A stuck
    drive-motor controller replaying 2 frames got a reference and a stale frame taken
    after each overrun of 3 periods (third outside review); a healthy sender's queued
    frames are taken in the same tick; a sender really silent for 40 ms of tasks run
    still starts a new sequence."""
    codec = FrameCodec()
    frames = [codec.encode("TMC_Status", {"tm_spd_rpm": 1190}, counter=c) for c in range(16)]
    stuck = Vcu(lib)
    healthy = Vcu(lib)
    for k in range(20):  # both in: the stuck one's loop starts after this
        for v in (stuck, healthy):
            v.rx_frames([frames[k % 16]])
            v.task_10ms()
    loop = [frames[2], frames[3]]  # its last two frames (counters 2, 3), round and round
    taken = 0
    for _ in range(5):
        for _ in range(10):
            taken += stuck.rx_frames([loop[0]]) + stuck.rx_frames([loop[1]])
            stuck.task_10ms()
        stuck.tick_missed(3)
        taken += stuck.rx_frames(loop + loop)  # what queued during the overrun
        stuck.task_10ms()
    assert taken == 0 and stuck.last_outputs().fault_flags & Fault.TM_LOST

    healthy.tick_missed(3)
    assert healthy.rx_frames([frames[20 % 16], frames[21 % 16], frames[22 % 16]]) == 3, "in sequence: taken"
    healthy.task_10ms()
    assert not healthy.last_outputs().fault_flags & Fault.TM_LOST
    for _ in range(4):
        healthy.task_10ms()  # 40 ms of tasks without a frame: a silence
    assert healthy.rx_frames([frames[9]]) == 0 and healthy.rx_frames([frames[10]]) == 1


def test_a_frozen_engine_ecu_repeating_slowly_keeps_the_engine_off(bench):
    """The review's case at system level: the engine ECU frozen (one frame, its speed
    400 rpm above the shaft) repeated every 40 ms. It was valid 3 tasks in 4: the
    clutch closed and the engine was fuelled 75 % of the time while the engine-speed
    cross-check, which needs 3 clutched samples in a row, never sampled. Now the
    engine side is lost for good: electric limp, the clutch open, no engine torque."""
    bench.set(v=60, acc=40)
    bench.step(50)
    bench.freeze_counter.add("ECU_Status")
    bench.override["ECU_Status"] = {"eng_spd_rpm": round(VEH.shaft_rpm_from_kmh(60)) + 400}
    outs = []
    for k in range(300):  # 3 s
        if k % 4 == 0:
            bench.drop.discard("ECU_Status")
        else:
            bench.drop.add("ECU_Status")
        outs.append(bench.step())
    late = outs[5:]
    assert all(o["faults"] & Fault.ENG_LOST for o in late)
    assert all(o["clutch_req"] == 0 and o["eng_trq_req_dNm"] == 0 for o in late)
    assert outs[-1]["tm_trq_req_dNm"] > 0, "the drive motor still drives"


def test_a_counter_jump_needs_13_frames_in_sequence(lib):
    """After an authentic frame ahead of the sequence (4 to 8 steps: a sender reset, a
    loop), the source counts again only at the 16 - e2e_max_counter_step = 13th frame in
    sequence; a repeated or older frame neither re-synchronises nor starts the count
    again, and a sender silent past its timeout is taken at its second frame (the first
    is the reference)."""
    vcu, codec = Vcu(lib), FrameCodec()

    def send(c: int) -> bool:
        return vcu.rx_frames([codec.encode("CHS_Speed", {"veh_spd_c01kmh": 0.0}, counter=c)]) == 1

    assert [send(c) for c in (0, 1, 2)] == [False, True, True], "the first frame is the reference"
    assert not send(7), "a jump of 5: rejected"
    taken = [send(c % 16) for c in range(8, 8 + 13)]
    assert taken == [False] * 12 + [True], "trusted again at the 13th in sequence"
    assert not send(2) and not send(4), "older, repeated: rejected"
    assert send(5), "... and the sequence goes on from the last accepted frame (4, no re-sync)"
    assert not send(5) and send(6), "a repeat costs one frame, not a re-synchronisation"
    for _ in range(4):
        vcu.task_10ms()  # 40 ms without a CHS_Speed frame: past its 30 ms timeout
    assert not send(13) and send(14), "silent past its timeout: a new reference, then taken"


def test_the_alive_counter_edges(lib):
    """The edges the first mutation sweep of the new counter rules left untested: a jump
    of 8 is ahead (it re-synchronises and the 13th frame in sequence is the first
    taken), one of 9 is older (no re-synchronisation: the frame after the last accepted
    one is taken); silent for exactly the 30 ms timeout is no restart, 40 ms is, and
    frames with a bad checksum do not end a silence; a restart ends a pending
    re-synchronisation. Each new Vcu takes its first frame as the reference (-1 here)."""
    codec = FrameCodec()

    def sender(vcu: Vcu):
        def send(c: int, good: bool = True) -> bool:
            fid, data = codec.encode("CHS_Speed", {"veh_spd_c01kmh": 0.0}, counter=c % 16)
            if not good:
                data = data[:-1] + bytes([data[-1] ^ 0xFF])
            return vcu.rx_frames([(fid, data)]) == 1

        return send

    def fresh() -> tuple[Vcu, object]:
        vcu = Vcu(lib)
        send = sender(vcu)
        assert not send(-1), "a new sequence's first frame: the reference"
        return vcu, send

    vcu, send = fresh()
    assert send(0) and not send(8), "a jump of 8: ahead"
    assert [send(c) for c in range(9, 22)] == [False] * 12 + [True]

    vcu, send = fresh()
    assert send(0) and not send(9) and send(1), "a step of 9 is older: the sequence goes on from 0"

    for tasks, restarts in ((3, False), (4, True)):
        vcu, send = fresh()
        assert send(0)
        for _ in range(tasks):
            vcu.task_10ms()
        assert not send(5), "a jump of 5, or a new reference"
        assert send(6) == restarts, f"{tasks * 10} ms silent: the successor taken only after a restart"

    vcu, send = fresh()
    assert send(0)
    for c in (3, 7, 11):  # foreign frames (bad checksum) during the silence
        vcu.task_10ms()
        assert not send(c, good=False)
    vcu.task_10ms()
    assert not send(5) and send(6), "40 ms without an authentic frame: a restart"

    vcu, send = fresh()  # silent from its reference on: 30 ms is no restart either
    for _ in range(3):
        vcu.task_10ms()
    assert send(0), "30 ms after the reference, in sequence: taken"

    vcu, send = fresh()
    assert send(0) and not send(7), "a jump: 13 frames in sequence pending"
    for _ in range(4):
        vcu.task_10ms()
    assert not send(2) and send(3), "the sender fell silent: the restart ends the wait"


def test_speed_lost_uses_motor_speed(bench):
    bench.drop.add("CHS_Speed")
    o = bench.step(10)
    assert o["faults"] & Fault.SPEED_LOST
    assert not o["faults"] & Fault.SAFE_STOP
    assert o["clutch_req"] == 1, "speed from the motor keeps the high-speed modes"


@pytest.mark.parametrize("how", ["drop", "tm_fault"])
def test_drive_motor_lost_is_safe_stop(bench, how):
    if how == "drop":
        bench.drop.add("TMC_Status")
    else:
        bench.set(tm_fault=3)
    o = bench.step(5)
    assert o["faults"] & Fault.SAFE_STOP and o["work_mode"] == WorkMode.SAFE
    assert o["tm_trq_req_dNm"] == o["eng_trq_req_dNm"] == o["isg_trq_req_dNm"] == 0
    assert o["clutch_req"] == 0 and o["eng_on_req"] == 0


def test_bms_lost_is_safe_stop(bench):
    bench.drop.add("BMS_Status")
    o = bench.step(7)  # 20 ms message: 60 ms timeout
    assert o["faults"] & Fault.BMS_LOST and o["faults"] & Fault.SAFE_STOP
    assert o["tm_trq_req_dNm"] == o["eng_trq_req_dNm"] == 0


@pytest.mark.parametrize("msg", ["ISG_Status", "ECU_Status"])
def test_engine_side_lost_is_electric_limp(bench, msg):
    bench.drop.add(msg)
    o = bench.step(5)
    assert o["eng_trq_req_dNm"] == 0 and o["isg_trq_req_dNm"] == 0 and o["clutch_req"] == 0
    assert o["tm_trq_req_dNm"] > 0, "the drive motor still drives"
    assert not o["faults"] & Fault.SAFE_STOP


def test_motor_limits_lost_means_no_motor_torque(bench):
    bench.set(v=20, acc=30)
    bench.drop.add("TMC_Limits")
    o = bench.step(10)
    assert o["faults"] & Fault.TM_LIM_LOST and o["tm_trq_req_dNm"] == 0


def test_bms_limits_lost_means_no_battery_power(bench):
    bench.set(v=20, acc=30)
    bench.drop.add("BMS_Limits")
    o = bench.step(10)
    assert o["faults"] & Fault.BMS_LIM_LOST and o["tm_trq_req_dNm"] == 0


def test_both_pedals_brake_overrides(bench):
    bench.set(acc=60, brk=20)
    o = bench.step(40)
    assert o["faults"] & Fault.PEDAL_BOTH and o["last"].td_Nm < 0
    bench.set(acc=60, brk=0)
    o = bench.step(5)
    assert o["last"].td_Nm <= 0, "override latched until the accelerator is released"
    bench.set(acc=0)
    bench.step(1)
    bench.set(acc=60)
    o = bench.step(20)
    assert o["last"].td_Nm > 0 and not o["faults"] & Fault.PEDAL_BOTH


def test_soc_jump_held_until_confirmed(bench):
    bench.set(soc=20)  # a 30 % jump
    o = bench.step(2)
    assert o["faults"] & Fault.SOC_JUMP and o["last"].soc_used_pct == 50.0
    assert o["energy_mode"] == EnergyMode.CD
    o = bench.step(8)  # 20 ms frames: 5 consistent ones confirm the new value
    assert o["last"].soc_used_pct == 20.0 and not o["faults"] & Fault.SOC_JUMP
    assert o["energy_mode"] == EnergyMode.CS


def test_soc_out_of_range_rejected(bench):
    bench.override["BMS_Status"] = {"soc_c01pct": 250.0}
    o = bench.step(4)
    assert o["faults"] & Fault.SIGNAL_RANGE and o["last"].soc_used_pct == 50.0


def test_accelerator_out_of_range_counts_as_released_until_released(lib):
    b = Bench(lib, v=20, acc=0)
    b.step(10)
    b.override["DRV_Pedal"] = {"acc_pedal_pml": 102.3}  # raw 1023 > 1000: a broken sensor
    o = b.step(1)
    assert o["faults"] & Fault.SIGNAL_RANGE and o["faults"] & Fault.ACC_RANGE
    o = b.step(100)
    assert o["last"].td_Nm == 0 and o["tm_trq_req_dNm"] == 0, "out of range counts as 0, not 100 %"
    b.override["DRV_Pedal"] = {"acc_pedal_pml": 40.0}  # back in range, but still pressed
    o = b.step(20)
    assert o["faults"] & Fault.ACC_RANGE and o["tm_trq_req_dNm"] == 0, "needs a release first"
    b.override["DRV_Pedal"] = {"acc_pedal_pml": 0.0}
    o = b.step(1)
    assert not o["faults"] & Fault.ACC_RANGE
    b.override["DRV_Pedal"] = {"acc_pedal_pml": 40.0}
    o = b.step(1)
    assert 0 < o["tm_trq_req_dNm"] <= 1000, "drive torque restarts from 0, rate limited"


def test_speed_implausible_opens_clutch(bench):
    bench.override["CHS_Speed"] = {"veh_spd_c01kmh": 80.0}  # motor says 50 km/h
    o = bench.step(9)
    assert not o["faults"] & Fault.SPEED_IMPLAUSIBLE, "debounced over 100 ms"
    o = bench.step(2)
    assert o["faults"] & Fault.SPEED_IMPLAUSIBLE
    assert o["clutch_req"] == 0 and o["eng_trq_req_dNm"] == 0


def test_unknown_and_short_frames_are_counted_and_ignored(bench):
    before = bench.step(1)
    for fid, data in [(0x7FF, bytes(8)), (0x123, b"\x01"), (0x110, b"\x00\x00"), (0x100, bytes(8)),
                      (0x230, bytes(9)[:7])]:
        bench.vcu.rx_frame(fid, data)
    stats = bench.vcu.rx_stats()
    assert stats["unknown_id"] == 3  # 0x7FF, 0x123, and the VCU's own 0x100
    assert stats["bad_length"] == 2
    after = bench.step(1)
    assert after["faults"] == before["faults"] == 0
    assert after["eng_trq_req_dNm"] == before["eng_trq_req_dNm"]


def test_isg_limits_lost_means_no_series_mode(lib):
    b = Bench(lib, soc=29.0, v=20, acc=20)
    o = b.step(30)
    assert o["work_mode"] == WorkMode.SERIES and o["isg_trq_req_dNm"] < 0
    b.drop.add("ISG_Limits")
    o = b.step(10)
    assert o["faults"] & Fault.ISG_LIM_LOST
    assert o["isg_trq_req_dNm"] == 0 and o["eng_trq_req_dNm"] == 0
    assert o["work_mode"] == WorkMode.PURE_ELECTRIC


def test_wheel_speed_out_of_range_uses_motor_speed(bench):
    bench.override["CHS_Speed"] = {"veh_spd_c01kmh": 160.0}
    o = bench.step(3)
    assert o["faults"] & Fault.SIGNAL_RANGE
    assert o["clutch_req"] == 1, "50 km/h from the motor keeps the clutch closed"


def test_frame_level_runs_the_same_rules_as_signal_level(lib):
    """The frame API's commands equal vcu_step's on the decoded (quantised) inputs."""
    from pyhil.controller import Inputs

    b = Bench(lib, soc=45.0, v=0.0, acc=0.0)
    ref = Vcu(lib)
    ref.step(Inputs(soc_pct=45.0, tm_trq_mot_max_Nm=2500, tm_trq_gen_max_Nm=2500, isg_trq_mot_max_Nm=1000,
                    isg_trq_gen_max_Nm=1000, p_dis_max_kW=150, p_chg_max_kW=100))  # the bench's key-on
    for k in range(300):
        v = min(60.0, 0.25 * k)
        b.set(v=v, acc=40.0 if k < 200 else 0.0, brk=0.0 if k < 200 else 15.0)
        o = b.step(1)["last"]
        n = round(VEH.shaft_rpm_from_kmh(v))
        r = ref.step(Inputs(soc_pct=45.0, veh_spd_kmh=round(v, 2), tm_spd_rpm=n,
                            acc_pedal_pct=b.state["acc"], brk_pedal_pct=b.state["brk"],
                            tm_trq_mot_max_Nm=2500, tm_trq_gen_max_Nm=2500, isg_trq_mot_max_Nm=1000,
                            isg_trq_gen_max_Nm=1000, p_dis_max_kW=150, p_chg_max_kW=100))
        assert o == r, f"step {k}"


def test_batch_frame_api_equals_single_frames(lib):
    a, b = Bench(lib), Bench(lib)
    for _ in range(50):
        frames = [b.codec.encode(n, sig) for n, sig in b.frames().items()]
        for fid, data in [a.codec.encode(n, sig) for n, sig in a.frames().items()]:
            a.vcu.rx_frame(fid, data)
        b.vcu.rx_frames(frames)
        assert a.vcu.task_10ms() == b.vcu.task_10ms_batch()
        a.t_ms += 10
        b.t_ms += 10
