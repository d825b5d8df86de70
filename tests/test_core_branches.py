"""The core's corners that driving never reaches: argument checks and refused contexts
of every public function, counters at their saturation, the fixed-point helpers at
their limits, and the few rule paths that only a wrong strategy or a wrong component
takes. Each test states the behaviour it pins down and takes its expectation from the
documentation (vcu_core.h, docs/safety.md, docs/faults.md), from physics or from the
exact saturation values, not from the code.

The fixed-point helpers (static inline in vcu_fxp.h) and counters that saturate only
after 2^32 events are reached through the test-only accessors of
firmware/vcu_c/test/vcu_test_api.c, which exist in libvcu.so alone.
"""

from __future__ import annotations

import ctypes as C
import math
import shutil
import subprocess
from pathlib import Path

import pytest
from bench import VEH, Bench

from pyhil.can.codec import FrameCodec
from pyhil.can.dbc import is_e2e, load_dbc
from pyhil.controller import (
    SAFETY_RULES,
    SRC_ALL,
    VCU_ERR_ARG,
    VCU_ERR_CALIB,
    VCU_ERR_REJECTED,
    VCU_ERR_STATE,
    VCU_OK,
    BindingError,
    EnergyMode,
    Fault,
    Inputs,
    RawCalib,
    RawFrame,
    RawInputs,
    RawOutputs,
    RawRxStats,
    Src,
    Vcu,
    WorkMode,
    load_library,
)

ROOT = Path(__file__).resolve().parent.parent
LIB = load_library()
CAL = Vcu.default_calib(LIB)
I32_MAX, I32_MIN = 2**31 - 1, -(2**31)
U32_MAX = 2**32 - 1

for _name, _args in {
    "vcu_test_fxp_abs": [C.c_int32], "vcu_test_fxp_sat_i64": [C.c_int64],
    "vcu_test_fxp_add_sat": [C.c_int32, C.c_int32], "vcu_test_fxp_sub_sat": [C.c_int32, C.c_int32],
    "vcu_test_fxp_neg_sat": [C.c_int32], "vcu_test_fxp_muldiv": [C.c_int32, C.c_int32, C.c_int32],
    "vcu_test_fxp_power_W": [C.c_int32, C.c_int32], "vcu_test_fxp_trq_from_power_dNm": [C.c_int32, C.c_int32],
    "vcu_test_fxp_lut": [C.POINTER(C.c_int16), C.POINTER(C.c_int16), C.c_uint8, C.c_int32],
}.items():
    getattr(LIB, _name).argtypes = _args
    getattr(LIB, _name).restype = C.c_int32
LIB.vcu_test_set_counters.argtypes = [C.c_void_p, C.c_uint32]
LIB.vcu_test_set_counters.restype = None
LIB.vcu_test_sizeof_split_in.restype = C.c_uint32
LIB.vcu_test_sizeof_split_out.restype = C.c_uint32
LIB.vcu_rx_ids.argtypes = [C.POINTER(C.c_uint16), C.c_uint32]
LIB.vcu_rx_ids.restype = C.c_uint32


def refused_context() -> C.Array:
    """A context whose vcu_init refused the calibration (vcu_core.h: it refuses every call)."""
    cal = RawCalib()
    C.memmove(C.byref(cal), C.byref(CAL), C.sizeof(RawCalib))
    cal.eta_elec_pct = 101
    ctx = C.create_string_buffer(LIB.vcu_sizeof_ctx())
    assert LIB.vcu_init(ctx, C.byref(cal)) == VCU_ERR_CALIB
    return ctx


def good_context() -> C.Array:
    ctx = C.create_string_buffer(LIB.vcu_sizeof_ctx())
    assert LIB.vcu_init(ctx, None) == VCU_OK
    return ctx


def stats(ctx) -> tuple[int, int, int]:
    s = RawRxStats()
    assert LIB.vcu_rx_stats(ctx, C.byref(s)) == VCU_OK
    return s.unknown_id, s.bad_length, s.bad_e2e


# The public API: argument checks and the refused context.


def test_a_refused_context_refuses_the_frame_level_calls_too():
    """vcu_core.h: "a context whose vcu_init() failed refuses every call": frames in,
    single or batched, and missed ticks are refused with VCU_ERR_STATE and count nothing."""
    ctx = refused_context()
    fid, data = FrameCodec().encode("DRV_Pedal", {"acc_pedal_pml": 0})
    assert LIB.vcu_rx_frame(ctx, fid, data, len(data)) == VCU_ERR_STATE
    frames = (RawFrame * 1)(RawFrame(fid, len(data), (C.c_uint8 * 8)(*data)))
    assert LIB.vcu_rx_frames(ctx, C.cast(frames, C.c_char_p), 1) == VCU_ERR_STATE
    assert LIB.vcu_tick_missed(ctx, 3) == VCU_ERR_STATE
    assert LIB.vcu_task_10ms(ctx) == VCU_ERR_STATE
    assert ctx.raw == bytes(len(ctx.raw)), "the refused context stays cleared: nothing received or counted"


def refused_everywhere(ctx) -> None:
    """Every call that takes the context refuses with VCU_ERR_STATE and writes nothing."""
    fid, data = FrameCodec().encode("DRV_Pedal", {"acc_pedal_pml": 0})
    frames = (RawFrame * 1)(RawFrame(fid, len(data), (C.c_uint8 * 8)(*data)))
    raw_in = RawInputs(valid=SRC_ALL)
    raw_out = RawOutputs(tm_trq_dNm=1234, fault_flags=0xA5A5)
    st = RawRxStats(7, 7, 7)
    frame = RawFrame(0x123, 3)
    batch = C.create_string_buffer(b"\xA5" * (C.sizeof(RawFrame) * 4), C.sizeof(RawFrame) * 4)
    hits = (C.c_uint32 * 8)(*([0xA5A5A5A5] * 8))
    assert LIB.vcu_step(ctx, C.byref(raw_in), C.byref(raw_out)) == VCU_ERR_STATE
    assert LIB.vcu_rx_frame(ctx, fid, data, len(data)) == VCU_ERR_STATE
    assert LIB.vcu_rx_frames(ctx, C.cast(frames, C.c_char_p), 1) == VCU_ERR_STATE
    assert LIB.vcu_task_10ms(ctx) == VCU_ERR_STATE
    assert LIB.vcu_tick_missed(ctx, 1) == VCU_ERR_STATE
    assert LIB.vcu_tx_pop(ctx, C.byref(frame)) == VCU_ERR_STATE, "an error, not 'queue empty'"
    assert LIB.vcu_tx_frames(ctx, batch, 4) == VCU_ERR_STATE, "an error, not '0 frames'"
    assert LIB.vcu_rx_stats(ctx, C.byref(st)) == VCU_ERR_STATE
    assert LIB.vcu_last_outputs(ctx, C.byref(raw_out)) == VCU_ERR_STATE
    assert LIB.vcu_safety_hits(ctx, hits, 8) == VCU_ERR_STATE
    assert (raw_out.tm_trq_dNm, raw_out.fault_flags) == (1234, 0xA5A5), "no outputs written"
    assert (st.unknown_id, st.bad_length, st.bad_e2e) == (7, 7, 7), "no statistics written"
    assert (frame.id, frame.dlc) == (0x123, 3) and batch.raw == b"\xA5" * len(batch.raw), "no frames written"
    assert list(hits) == [0xA5A5A5A5] * 8, "no hit counts written"


def test_a_refused_context_refuses_the_queries_and_the_transmit_queue():
    """Review F10: vcu_core.h promises that a context whose vcu_init failed refuses every
    call, but vcu_last_outputs and vcu_rx_stats answered VCU_OK, vcu_tx_pop 0 ("queue
    empty"), vcu_tx_frames 0 frames and vcu_safety_hits wrote 8 entries. Each now
    returns VCU_ERR_STATE and writes nothing, the count functions included."""
    refused_everywhere(refused_context())


def test_a_zeroed_context_never_initialised_is_refused():
    """A vcu_t of zeroed memory (a static one before vcu_init; the binding's buffer) is
    refused like a failed init. Memory never written is not detectable: vcu_init first."""
    refused_everywhere(C.create_string_buffer(LIB.vcu_sizeof_ctx()))


def test_a_running_context_reinitialised_with_a_bad_calibration_forgets_its_state():
    """vcu_init with a refused calibration on a context that was running: nothing of
    the old run answers any more (outputs, counters, queue, hit counts)."""
    vcu = Vcu(LIB)
    for _ in range(10):
        vcu.task_10ms()
    LIB.vcu_rx_frame(vcu._ctx, 0x7FF, b"\0" * 8, 8)
    LIB.vcu_task_10ms(vcu._ctx)  # frames left in the queue
    bad = Vcu.default_calib(LIB)
    bad.eta_elec_pct = 101
    assert LIB.vcu_init(vcu._ctx, C.byref(bad)) == VCU_ERR_CALIB
    refused_everywhere(vcu._ctx)


def test_the_binding_raises_on_every_call_after_a_refused_reset():
    """The binding passes the refusal on: after reset() raised, a call does not look
    like a quiet controller (no frames, zero outputs) but raises BindingError too."""
    vcu = Vcu(LIB)
    vcu.calib.eta_elec_pct = 101
    with pytest.raises(BindingError, match="eta_elec_pct"):
        vcu.reset()
    fid, data = FrameCodec().encode("DRV_Pedal", {"acc_pedal_pml": 0})
    calls = [lambda: vcu.step(Inputs()), lambda: vcu.step_raw(RawInputs()), vcu.task_10ms, vcu.task_10ms_batch,
             vcu.rx_stats, vcu.last_outputs, vcu.safety_hits, lambda: vcu.rx_frame(fid, data),
             lambda: vcu.rx_frames([(fid, data)])]
    for call in calls:
        with pytest.raises(BindingError, match="refused by the controller"):
            call()
    vcu.calib.eta_elec_pct = 90
    vcu.reset()
    assert vcu.task_10ms(), "a good calibration through reset() makes it usable again"


def test_every_public_function_checks_its_pointers():
    """NULL for any pointer: VCU_ERR_ARG from every function taking a context, those
    returning a count too (vcu_core.h: "returns how many, or < 0"); 0 from vcu_rx_ids,
    which takes no context and returns a count only."""
    ctx = good_context()
    raw_in, raw_out, frame, rx = RawInputs(), RawOutputs(), RawFrame(), RawRxStats()
    buf = C.create_string_buffer(C.sizeof(RawFrame) * 4)
    hits = (C.c_uint32 * 8)()
    assert LIB.vcu_step(None, C.byref(raw_in), C.byref(raw_out)) == VCU_ERR_ARG
    assert LIB.vcu_step(ctx, C.byref(raw_in), None) == VCU_ERR_ARG
    assert LIB.vcu_step(ctx, None, C.byref(raw_out)) == VCU_ERR_ARG
    assert LIB.vcu_tx_pop(None, C.byref(frame)) == VCU_ERR_ARG
    assert LIB.vcu_rx_frames(None, buf, 1) == VCU_ERR_ARG
    assert LIB.vcu_rx_frames(ctx, None, 1) == VCU_ERR_ARG, "frames to read but no array"
    assert LIB.vcu_tx_frames(None, buf, 4) == VCU_ERR_ARG
    assert LIB.vcu_tx_frames(ctx, None, 4) == VCU_ERR_ARG
    assert LIB.vcu_rx_ids(None, 16) == 0
    assert LIB.vcu_rx_stats(None, C.byref(rx)) == VCU_ERR_ARG
    assert LIB.vcu_rx_stats(ctx, None) == VCU_ERR_ARG
    assert LIB.vcu_last_outputs(None, C.byref(raw_out)) == VCU_ERR_ARG
    assert LIB.vcu_last_outputs(ctx, None) == VCU_ERR_ARG
    assert LIB.vcu_safety_hits(None, hits, 8) == VCU_ERR_ARG
    assert LIB.vcu_safety_hits(ctx, None, 8) == VCU_ERR_ARG
    assert LIB.vcu_calib_problem(None) == b"no calibration (NULL)"
    assert LIB.vcu_step(ctx, C.byref(raw_in), C.byref(raw_out)) == VCU_OK, "the context is still usable"


def test_an_empty_batch_is_accepted_without_an_array():
    """vcu_rx_frames with n = 0 hands in nothing: no array needed, 0 accepted."""
    ctx = good_context()
    assert LIB.vcu_rx_frames(ctx, None, 0) == 0
    assert stats(ctx) == (0, 0, 0)


def test_a_batch_counts_only_the_frames_it_accepted():
    """vcu_rx_frames returns how many of the block were accepted; the others are counted
    by why they were dropped (unknown identifier, length, E2E)."""
    ctx = good_context()
    codec = FrameCodec()
    good = [codec.encode("DRV_Pedal", {"acc_pedal_pml": 0}), codec.encode("CHS_Speed", {"veh_spd_c01kmh": 10}),
            codec.encode("BMS_Status", {"soc_c01pct": 50})]
    fid, data = codec.encode("TMC_Status", {"tm_spd_rpm": 0})
    block = [*good, (fid, bytes([data[0] ^ 1]) + data[1:]), (0x7FF, b"\0" * 8), (fid, data[:3])]

    def send(block) -> int:
        frames = (RawFrame * len(block))(*(RawFrame(i, len(d), (C.c_uint8 * 8)(*d)) for i, d in block))
        return LIB.vcu_rx_frames(ctx, C.cast(frames, C.c_char_p), len(block))

    assert send(good) == 0, "each sender's first frame: its counter's reference, not counted"
    good = [codec.encode("DRV_Pedal", {"acc_pedal_pml": 0}), codec.encode("CHS_Speed", {"veh_spd_c01kmh": 10}),
            codec.encode("BMS_Status", {"soc_c01pct": 50})]
    assert send([*good, *block[3:]]) == 3
    assert stats(ctx) == (1, 1, 1)


def test_a_frame_without_data_is_dropped_as_a_bad_length():
    """vcu_rx_frame with no data pointer: rejected and counted as a bad length, as a
    short frame is; the input it would have carried stays unknown."""
    vcu = Vcu(LIB)
    fid, _ = FrameCodec().encode("TMC_Status", {"tm_spd_rpm": 0})
    assert LIB.vcu_rx_frame(vcu._ctx, fid, None, 6) == VCU_ERR_REJECTED
    assert vcu.rx_stats() == {"unknown_id": 0, "bad_length": 1, "bad_e2e": 0}
    vcu.task_10ms()
    assert vcu.last_outputs().fault_flags & Fault.TM_LOST


def test_safety_hits_writes_at_most_one_entry_per_rule():
    """vcu_safety_hits(n > 9) writes the 9 counts (R1-R8 and the fallback) and leaves
    the rest alone."""
    ctx = good_context()
    hits = (C.c_uint32 * 12)(*([0xA5A5A5A5] * 12))
    assert LIB.vcu_safety_hits(ctx, hits, 12) == len(SAFETY_RULES) == 9
    assert list(hits[:9]) == [0] * 9
    assert list(hits[9:]) == [0xA5A5A5A5] * 3
    assert LIB.vcu_safety_hits(ctx, hits, 3) == 3


def test_the_queue_holds_exactly_the_frames_of_the_task():
    """Each task sends the two commands, and status and diagnostics every 100 ms
    (VCU_Status cycle), in that order; nothing is left in the queue after them."""
    vcu = Vcu(LIB)
    sent = [[fid for fid, _ in vcu.task_10ms()] for _ in range(12)]
    assert sent[0] == sent[10] == [0x100, 0x101, 0x300, 0x301]
    assert all(s == [0x100, 0x101] for k, s in enumerate(sent) if k % 10)
    assert LIB.vcu_tx_pop(vcu._ctx, C.byref(RawFrame())) == 0
    batch = C.create_string_buffer(C.sizeof(RawFrame) * 8)
    LIB.vcu_task_10ms(vcu._ctx)
    assert LIB.vcu_tx_frames(vcu._ctx, batch, 8) == 2, "two frames, whatever room is offered"


# Coverage exclusions stand on these (docs/safety.md, "Coverage exclusions").


def test_every_message_the_vcu_receives_carries_e2e():
    """vcu_rx_frame's branch for a received message without alive counter and checksum
    is excluded from the coverage figure because there is none: every identifier the
    controller receives (vcu_rx_ids) is E2E-protected in the DBC."""
    ids = (C.c_uint16 * 32)()
    n = LIB.vcu_rx_ids(ids, 32)
    db = load_dbc()
    received = [db.get_message_by_frame_id(ids[i]) for i in range(n)]
    assert n == 9 and all(is_e2e(m) for m in received), [m.name for m in received if not is_e2e(m)]


def test_only_libvcu_so_holds_the_test_accessors():
    """The test-only accessors are in libvcu.so and in no build of the core a port or the
    MCU links (firmware/CMakeLists.txt)."""
    assert hasattr(LIB, "vcu_test_set_counters")
    nm = shutil.which("nm")
    if nm is None:
        pytest.skip("nm missing")
    core = ROOT / "build" / "host" / "libvcu_core.a"
    assert core.is_file(), "make build builds it"
    syms = subprocess.run([nm, str(core)], capture_output=True, text=True, check=True).stdout
    assert "vcu_test_" not in syms and "vcu_safety_tx" in syms
    image = ROOT / "build" / "cortex-m4" / "vcu_golden_mcu.elf"
    arm_nm = shutil.which("arm-none-eabi-nm")
    if image.is_file() and arm_nm is not None:
        syms = subprocess.run([arm_nm, str(image)], capture_output=True, text=True, check=True).stdout
        assert "vcu_test_" not in syms and "vcu_step" in syms


# Saturating counters: preset near 2^32 with the test accessor, they stop at UINT32_MAX.


def test_receive_counters_stop_at_uint32_max():
    """The free-running drop counters saturate rather than wrap (vcu_rx_stats); VCU_Diag
    carries them modulo 2^16 (docs/faults.md), so it reads 65535."""
    vcu = Vcu(LIB)
    codec = FrameCodec()
    LIB.vcu_test_set_counters(vcu._ctx, U32_MAX - 1)
    fid, data = codec.encode("TMC_Status", {"tm_spd_rpm": 0})
    for _ in range(3):
        vcu.rx_frame(0x7FF, b"\0" * 8)
        vcu.rx_frame(fid, data[:3])
        vcu.rx_frame(fid, bytes([data[0] ^ 1]) + data[1:])
    assert vcu.rx_stats() == {"unknown_id": U32_MAX, "bad_length": U32_MAX, "bad_e2e": U32_MAX}
    diag = dict(vcu.task_10ms())[0x301]
    sig = codec.decode(0x301, diag)
    assert sig["rx_unknown_frames"] == sig["rx_bad_length_frames"] == sig["rx_bad_e2e_frames"] == 65535


@pytest.mark.parametrize("value", [0, 1000, 7282, 0x10005, U32_MAX])
def test_diag_frame_sums_the_safety_hits_modulo_2_16(value):
    """VCU_Diag.safety_clamps is the sum of the rules' hit counts modulo 2^16 (a receiver
    takes differences; docs/faults.md): 9 x 7282 wraps to 2, 9 x 0x10005 reads 45
    (vcu_can.c: the sum's start, its loop and its masks)."""
    vcu = Vcu(LIB)
    codec = FrameCodec()
    LIB.vcu_test_set_counters(vcu._ctx, value)
    diag = codec.decode(0x301, dict(vcu.task_10ms())[0x301])
    expected = sum(h & 0xFFFF for h in vcu.safety_hits().values()) & 0xFFFF
    assert diag["safety_clamps"] == expected == (len(vcu.safety_hits()) * (value & 0xFFFF)) & 0xFFFF


def test_safety_hit_counters_stop_at_uint32_max():
    """Rolling back with the brake pressed, rule R3 (direction) changes the strategy's
    regeneration every step (docs/safety.md); its count stops at UINT32_MAX, and the
    rules that changed nothing keep theirs."""
    vcu = Vcu(LIB)
    back = Inputs(soc_pct=50.0, veh_spd_kmh=10.0, tm_spd_rpm=-VEH.shaft_rpm_from_kmh(10.0), brk_pedal_pct=30.0)
    vcu.step(Inputs(soc_pct=50.0))
    LIB.vcu_test_set_counters(vcu._ctx, U32_MAX - 2)
    for _ in range(5):
        out = vcu.step(back)
    hits = vcu.safety_hits()
    assert out.energy_mode == EnergyMode.CD and out.tm_trq_Nm >= 0
    assert hits["direction"] == U32_MAX
    assert hits["limits"] == hits["rate"] == U32_MAX - 2


@pytest.mark.parametrize("bad", [3, 255, 256, 257])
def test_a_long_run_of_bad_frames_keeps_the_source_lost(lib, bad):
    """docs/faults.md: three bad frames in a row (checksum) make a source lost. The run
    count saturates: 256 bad frames between two tasks must not read as 0 bad frames
    (a wrapping 8-bit count would call TMC_Status healthy again). The next authentic
    frame brings it back."""
    b = Bench(lib, soc=50.0, v=30.0, acc=0.0)
    b.step(5)
    assert not b.vcu.last_outputs().fault_flags & Fault.TM_LOST
    sig = {"tm_spd_rpm": round(VEH.shaft_rpm_from_kmh(30.0))}
    fid, data = b.codec.encode("TMC_Status", sig, counter=0)
    before = b.vcu.rx_stats()["bad_e2e"]
    for _ in range(bad):
        b.vcu.rx_frame(fid, bytes([data[0] ^ 1]) + data[1:])
    b.vcu.task_10ms()  # within the timeout of the last good frame: lost by E2E alone
    b.t_ms += 10
    assert b.vcu.last_outputs().fault_flags & Fault.TM_LOST
    assert b.vcu.rx_stats()["bad_e2e"] == before + bad
    b.step(1)
    assert not b.vcu.last_outputs().fault_flags & Fault.TM_LOST


# Signal-level supervision (vcu_step).


def test_accelerator_out_of_range_is_a_range_fault_and_no_torque():
    """docs/faults.md: accelerator raw > 100 % counts as 0 (ACC_RANGE, SIGNAL_RANGE)."""
    vcu = Vcu(LIB)
    inp = Inputs(soc_pct=50.0, veh_spd_kmh=20.0, tm_spd_rpm=VEH.shaft_rpm_from_kmh(20.0))
    vcu.step(inp)
    raw = inp.to_raw()
    raw.acc_pedal_pml = 1001
    out = vcu.step_raw(raw)
    assert out.fault_flags & Fault.SIGNAL_RANGE and out.fault_flags & Fault.ACC_RANGE
    assert out.tm_trq_dNm <= 0 and out.td_dNm <= 0


def test_brake_pedal_out_of_range_is_a_range_fault_clamped_to_full_braking():
    """docs/faults.md: brake pedal raw > 100 % is clamped to 100 % (SIGNAL_RANGE): it
    asks exactly the braking of a full pedal, not more."""
    def brake(pml: int) -> RawOutputs:
        vcu = Vcu(LIB)
        inp = Inputs(soc_pct=50.0, veh_spd_kmh=20.0, tm_spd_rpm=VEH.shaft_rpm_from_kmh(20.0))
        vcu.step(inp)
        raw = inp.to_raw()
        raw.brk_pedal_pml = pml
        out = vcu.step_raw(raw)
        return RawOutputs.from_buffer_copy(out)

    full, over = brake(1000), brake(1200)
    assert not full.fault_flags & Fault.SIGNAL_RANGE and over.fault_flags & Fault.SIGNAL_RANGE
    assert over.td_dNm == full.td_dNm == -6700 * 1000 // 100, "the full pedal's 6700 Nm at the shaft"
    assert over.brk_fric_daNm == full.brk_fric_daNm > 0 and over.tm_trq_dNm == full.tm_trq_dNm


def test_no_state_of_charge_yet_means_safe_stop():
    """docs/faults.md: safe stop until the battery's SoC is known; a SoC above 100 % is
    rejected (SIGNAL_RANGE), so a BMS reporting only that keeps the controller in safe
    stop with the energy mode frozen, and the first valid SoC ends it."""
    vcu = Vcu(LIB)
    raw = Inputs(soc_pct=50.0, veh_spd_kmh=20.0, tm_spd_rpm=VEH.shaft_rpm_from_kmh(20.0)).to_raw()
    raw.soc_c01pct = 10001
    for _ in range(3):
        out = vcu.step_raw(raw)
        assert out.work_mode == WorkMode.SAFE
        assert out.fault_flags & Fault.SAFE_STOP and out.fault_flags & Fault.SIGNAL_RANGE
        assert out.energy_mode == EnergyMode.EV and out.tm_trq_dNm == 0
    raw.soc_c01pct = 5000
    out = vcu.step_raw(raw)
    assert out.work_mode != WorkMode.SAFE and not out.fault_flags & Fault.SAFE_STOP
    assert out.energy_mode == EnergyMode.CD and out.soc_used_c01pct == 5000


# The safety layer's hooks on their own, with a mirror of vcu_safety_t to read the
# hit counters.


class SafetyState(C.Structure):
    """Mirror of vcu_safety_t (vcu_core.h), checked against vcu_sizeof_safety."""

    _fields_ = [
        ("acc_fault", C.c_uint8), ("release_wait", C.c_uint8), ("brake_override", C.c_uint8),
        ("clutch_prev", C.c_uint8), ("brk_held_pml", C.c_uint16), ("drive_prev_dNm", C.c_int32),
        ("tm_hist_dNm", C.c_int16 * 3), ("isg_hist_dNm", C.c_int16 * 3), ("eng_hist_dNm", C.c_int16 * 3),
        ("trq_mon_run", C.c_uint8 * 3), ("trq_fault", C.c_uint8), ("trq_fault_pressed", C.c_uint8),
        ("clutch_steps", C.c_uint8), ("eng_spd_run", C.c_uint8), ("eng_spd_fault", C.c_uint8),
        ("eng_spd_fault_pressed", C.c_uint8), ("hits", C.c_uint32 * 9),
    ]


assert C.sizeof(SafetyState) == LIB.vcu_sizeof_safety()
R = {name: i for i, name in enumerate(SAFETY_RULES)}


class Layer:
    """The two hooks around a proposal, with ideal actuators (each machine reports the
    command let through last step)."""

    def __init__(self) -> None:
        self.s = SafetyState()
        LIB.vcu_safety_init(C.byref(self.s))
        self.last = RawOutputs()

    def step(self, proposal: dict, **inputs: int) -> RawOutputs:
        fields = dict(valid=SRC_ALL, acc_pedal_pml=0, brk_pedal_pml=0, tm_spd_rpm=1500, eng_spd_rpm=1500,
                      tm_trq_mot_max_dNm=20000, tm_trq_gen_max_dNm=20000, isg_trq_mot_max_dNm=6000,
                      isg_trq_gen_max_dNm=6000, p_dis_max_hW=3000, p_chg_max_hW=3000, soc_c01pct=5000,
                      tm_trq_act_dNm=self.last.tm_trq_dNm, isg_trq_act_dNm=self.last.isg_trq_dNm,
                      eng_trq_act_dNm=self.last.eng_trq_dNm)
        fields.update(inputs)
        i = RawInputs(**fields)
        LIB.vcu_safety_rx(C.byref(self.s), C.byref(CAL), C.byref(i), C.byref(C.c_uint32(0)))
        o = RawOutputs(**proposal)
        LIB.vcu_safety_tx(C.byref(self.s), C.byref(CAL), C.byref(i), C.byref(o))
        self.last = o
        return o


CLUTCHED = {"clutch_closed": 1, "eng_on": 1}


def test_engine_speed_cross_check_counts_up_and_down_and_holds_until_released():
    """R4b (docs/safety.md): with the clutch closed 3 steps and more, an ECU speed more
    than 150 rpm off the shaft for 10 steps (a count of 3 up per step off, 1 down per
    agreeing step, to 30) is ENG_SPEED_IMPLAUSIBLE: 5 off, 1 on, 5 off is 29, not yet;
    the next one off sets it and the clutch opens. It then holds while the
    accelerator is pressed and clears once it is released."""
    layer = Layer()
    for _ in range(4):
        o = layer.step(CLUTCHED, acc_pedal_pml=300)
        assert o.clutch_closed and not o.fault_flags & Fault.ENG_SPEED_IMPLAUSIBLE
    for eng in [1700] * 5 + [1500] + [1700] * 5:
        o = layer.step(CLUTCHED, acc_pedal_pml=300, eng_spd_rpm=eng)
        assert o.clutch_closed and not o.fault_flags & Fault.ENG_SPEED_IMPLAUSIBLE
    assert layer.s.eng_spd_run == 29
    o = layer.step(CLUTCHED, acc_pedal_pml=300, eng_spd_rpm=1700)
    assert o.fault_flags & Fault.ENG_SPEED_IMPLAUSIBLE
    assert not o.clutch_closed and not o.eng_on
    for _ in range(20):  # the clutch is open, so nothing is compared: the fault holds
        o = layer.step(CLUTCHED, acc_pedal_pml=300, eng_spd_rpm=1500)
        assert o.fault_flags & Fault.ENG_SPEED_IMPLAUSIBLE and not o.clutch_closed
    o = layer.step(CLUTCHED, acc_pedal_pml=0, eng_spd_rpm=1500)
    assert not o.fault_flags & Fault.ENG_SPEED_IMPLAUSIBLE
    o = layer.step(CLUTCHED, acc_pedal_pml=0, eng_spd_rpm=1500)
    assert o.clutch_closed, "re-armed by the release: the clutch may close again"


def test_a_rule_changing_only_eng_on_counts_as_a_clamp():
    """R4 with the engine side lost (ECU_Status): engine off. A proposal whose only
    change is eng_on 1 -> 0 is a change of a command: SAFETY_CLAMP and a hit of R4."""
    layer = Layer()
    o = layer.step({"eng_on": 1, "eng_spd_req_rpm": 0}, valid=SRC_ALL & ~Src.ENG)
    assert not o.eng_on
    assert o.fault_flags & Fault.SAFETY_CLAMP
    assert layer.s.hits[R["engine_speed"]] == 1 and sum(layer.s.hits) == 1


def test_a_rule_changing_only_the_clutch_counts_as_a_clamp():
    """R4: the clutch closes only at a shaft speed >= 1200 rpm. A proposal closing it at
    300 rpm with no torque anywhere changes only the clutch: SAFETY_CLAMP, one R4 hit."""
    layer = Layer()
    o = layer.step({"clutch_closed": 1}, tm_spd_rpm=300, eng_spd_rpm=300)
    assert not o.clutch_closed
    assert o.fault_flags & Fault.SAFETY_CLAMP
    assert layer.s.hits[R["engine_speed"]] == 1 and sum(layer.s.hits) == 1


def test_the_hit_count_of_a_rule_stops_at_uint32_max():
    """vcu_safety_hits counts the steps in which each rule changed a command; at
    UINT32_MAX it stays there."""
    layer = Layer()
    layer.s.hits[R["engine_speed"]] = U32_MAX - 1
    for _ in range(3):
        layer.step({"eng_on": 1}, valid=SRC_ALL & ~Src.ENG)
    assert layer.s.hits[R["engine_speed"]] == U32_MAX


# The split on its own (vcu_rules.h): the engine only where it is allowed.


class SplitIn(C.Structure):
    _fields_ = [
        ("energy_mode", C.c_uint8), ("clutch_closed", C.c_uint8), ("engine_allowed", C.c_uint8),
        ("soc_c01pct", C.c_uint16), ("td_dNm", C.c_int32), ("shaft_rpm", C.c_int32), ("eng_rpm", C.c_int32),
        ("v_c01kmh", C.c_uint16), ("brk_pml", C.c_uint16), ("tm_mot_max_dNm", C.c_int32),
        ("tm_gen_max_dNm", C.c_int32), ("isg_mot_max_dNm", C.c_int32), ("isg_gen_max_dNm", C.c_int32),
        ("p_dis_max_W", C.c_int32), ("p_chg_max_W", C.c_int32), ("regen_act_dNm", C.c_int32),
    ]


class SplitOut(C.Structure):
    _fields_ = [
        ("tm_dNm", C.c_int32), ("isg_dNm", C.c_int32), ("eng_dNm", C.c_int32), ("brk_fric_shaft_dNm", C.c_int32),
        ("apu_spd_rpm", C.c_int32), ("eng_on", C.c_uint8), ("work_mode", C.c_uint8), ("series_sub", C.c_uint8),
    ]


def test_the_split_keeps_the_engine_off_the_shaft_when_it_is_not_allowed():
    """vcu_split puts the engine on the shaft only with the clutch closed AND the engine
    allowed (healthy engine and ISG): with the clutch reported closed but the engine not
    allowed, the drive motor alone gives the demand (PURE_ELECTRIC). The same inputs
    with the engine allowed do use it."""
    assert C.sizeof(SplitIn) == LIB.vcu_test_sizeof_split_in()
    assert C.sizeof(SplitOut) == LIB.vcu_test_sizeof_split_out()
    LIB.vcu_split.argtypes = [C.POINTER(SplitIn), C.POINTER(RawCalib), C.POINTER(SplitOut)]
    LIB.vcu_split.restype = None
    rpm = round(VEH.shaft_rpm_from_kmh(50.0))
    s = SplitIn(energy_mode=EnergyMode.CS, clutch_closed=1, engine_allowed=1, soc_c01pct=2500, td_dNm=5000,
                shaft_rpm=rpm, eng_rpm=rpm, v_c01kmh=5000, tm_mot_max_dNm=25000, tm_gen_max_dNm=25000,
                isg_mot_max_dNm=10000, isg_gen_max_dNm=10000, p_dis_max_W=150000, p_chg_max_W=100000)
    out = SplitOut()
    LIB.vcu_split(C.byref(s), C.byref(CAL), C.byref(out))
    assert out.eng_dNm > 0 and out.eng_on, "allowed: the engine drives in CS"
    s.engine_allowed = 0
    LIB.vcu_split(C.byref(s), C.byref(CAL), C.byref(out))
    assert out.eng_dNm == 0 and out.isg_dNm == 0 and not out.eng_on
    assert out.work_mode == WorkMode.PURE_ELECTRIC and out.tm_dNm == 5000


# The fixed-point helpers (vcu_fxp.h) at their limits, through the test accessors.


def test_abs_and_negation_saturate_at_int32_min():
    """|INT32_MIN| and -INT32_MIN do not fit int32: both give INT32_MAX, not INT32_MIN."""
    assert LIB.vcu_test_fxp_abs(I32_MIN) == I32_MAX
    assert LIB.vcu_test_fxp_abs(I32_MIN + 1) == I32_MAX
    assert LIB.vcu_test_fxp_abs(-7) == 7 and LIB.vcu_test_fxp_abs(7) == 7
    assert LIB.vcu_test_fxp_neg_sat(I32_MIN) == I32_MAX
    assert LIB.vcu_test_fxp_neg_sat(I32_MAX) == I32_MIN + 1
    assert LIB.vcu_test_fxp_neg_sat(-5) == 5


def test_the_64_bit_saturation_clamps_both_sides():
    for x, want in [(2**31, I32_MAX), (2**63 - 1, I32_MAX), (I32_MAX, I32_MAX), (-(2**31) - 1, I32_MIN),
                    (-(2**63), I32_MIN), (I32_MIN, I32_MIN), (-12345, -12345)]:
        assert LIB.vcu_test_fxp_sat_i64(x) == want, x
    assert LIB.vcu_test_fxp_add_sat(I32_MAX, 1) == I32_MAX
    assert LIB.vcu_test_fxp_add_sat(I32_MIN, -1) == I32_MIN
    assert LIB.vcu_test_fxp_sub_sat(I32_MIN, 1) == I32_MIN
    assert LIB.vcu_test_fxp_sub_sat(I32_MAX, -1) == I32_MAX
    assert LIB.vcu_test_fxp_add_sat(-3, 5) == 2


def test_muldiv_rounds_toward_zero_saturates_and_guards_a_zero_denominator():
    """x * num / den in 64 bits, toward zero, saturated; den 0 gives 0 (vcu_fxp.h)."""
    assert LIB.vcu_test_fxp_muldiv(1000, 7, 0) == 0
    assert LIB.vcu_test_fxp_muldiv(I32_MAX, I32_MAX, 0) == 0
    assert LIB.vcu_test_fxp_muldiv(-7, 1, 2) == -3 and LIB.vcu_test_fxp_muldiv(7, 1, 2) == 3
    assert LIB.vcu_test_fxp_muldiv(I32_MAX, I32_MAX, 1) == I32_MAX
    assert LIB.vcu_test_fxp_muldiv(I32_MAX, I32_MIN, 1) == I32_MIN
    assert LIB.vcu_test_fxp_muldiv(I32_MAX, I32_MAX, I32_MAX) == I32_MAX


def test_power_and_torque_follow_p_equals_t_omega():
    """P = T * omega, with T in 0.1 Nm and n in rpm: 100 Nm at 1000 rpm is 10472 W, and
    back; no torque at standstill where no power flows (division by zero guarded)."""
    omega = 1000 * 2 * math.pi / 60
    assert LIB.vcu_test_fxp_power_W(1000, 1000) == round(100 * omega)
    assert LIB.vcu_test_fxp_power_W(-1000, 1000) == -round(100 * omega)
    assert LIB.vcu_test_fxp_trq_from_power_dNm(10472, 1000) == round(10472 / omega * 10)
    assert LIB.vcu_test_fxp_trq_from_power_dNm(10472, 0) == 0
    assert LIB.vcu_test_fxp_trq_from_power_dNm(-5000, 0) == 0
    top = LIB.vcu_test_fxp_power_W(32767, 1000000)
    assert top < I32_MAX and top == pytest.approx(3276.7 * 1e6 * 2 * math.pi / 60, rel=1e-5)
    # saturated at the int32 ends, without overflowing 64 bits on the way (UBSan in
    # make sanitize: the old speed clamp let 2^31 * 10^6 * 10472 overflow)
    for trq, rpm, want in (
        (32767, I32_MAX, I32_MAX),
        (I32_MAX, I32_MAX, I32_MAX),
        (I32_MIN, I32_MAX, I32_MIN),
        (I32_MIN, I32_MIN, I32_MAX),
        (I32_MAX, -1000000, I32_MIN),
        (1, I32_MAX, 22488448),
    ):
        assert LIB.vcu_test_fxp_power_W(trq, rpm) == want, (trq, rpm)


def lut(xs: list[int], ys: list[int], x: int) -> int:
    n = len(xs)
    return LIB.vcu_test_fxp_lut((C.c_int16 * max(n, 1))(*xs), (C.c_int16 * max(n, 1))(*ys), n, x)


def test_lookup_table_clamps_interpolates_and_survives_bad_tables():
    """vcu_fxp.h: clamped at both ends, linear between points, toward zero; a table with
    no points reads 0; a repeated breakpoint (a step) divides by nothing and reads the
    left value at the step, the right one beyond it."""
    xs, ys = [0, 100, 200], [1000, 2000, -1000]
    assert [lut(xs, ys, x) for x in (-50, 0, 50, 100, 150, 199, 200, 400)] == [
        1000, 1000, 1500, 2000, 500, -970, -1000, -1000]
    assert lut([], [], 5) == 0
    assert lut([10], [7], -100) == lut([10], [7], 100) == 7
    step_x, step_y = [0, 10, 10, 20], [0, 100, 200, 300]
    assert [lut(step_x, step_y, x) for x in (5, 10, 11, 15, 20)] == [50, 100, 210, 250, 300]
