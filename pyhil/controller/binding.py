"""ctypes binding to the controller core (libvcu.so, built by `make build`).

The one place where physical units meet the firmware's fixed-point signals: `Inputs`
and `Outputs` are in physical units; `RawInputs`/`RawOutputs` mirror the C structs.
The struct mirrors are checked against the library's own sizeof at load time.
"""

from __future__ import annotations

import ctypes as C
import os
import struct
from dataclasses import dataclass
from pathlib import Path

from pyhil import resources
from pyhil.controller.types import (
    SAFETY_RULES,
    SRC_ALL,
    VCU_ERR_STATE,
    VCU_OK,
    EnergyMode,
    SeriesSub,
    WorkMode,
)
from pyhil.errors import UserError


class BindingError(UserError):
    """The controller library is missing or does not match this binding."""


class RawInputs(C.Structure):
    _fields_ = [
        ("valid", C.c_uint16),
        ("acc_pedal_pml", C.c_uint16),
        ("brk_pedal_pml", C.c_uint16),
        ("charge_event", C.c_uint8),
        ("veh_spd_c01kmh", C.c_uint16),
        ("tm_spd_rpm", C.c_int16),
        ("eng_spd_rpm", C.c_int16),
        ("tm_trq_mot_max_dNm", C.c_uint16),
        ("tm_trq_gen_max_dNm", C.c_uint16),
        ("isg_trq_mot_max_dNm", C.c_uint16),
        ("isg_trq_gen_max_dNm", C.c_uint16),
        ("soc_c01pct", C.c_uint16),
        ("p_dis_max_hW", C.c_uint16),
        ("p_chg_max_hW", C.c_uint16),
        ("tm_trq_act_dNm", C.c_int16),
        ("isg_trq_act_dNm", C.c_int16),
        ("eng_trq_act_dNm", C.c_int16),
    ]


class RawOutputs(C.Structure):
    _fields_ = [
        ("tm_trq_dNm", C.c_int16),
        ("isg_trq_dNm", C.c_int16),
        ("eng_trq_dNm", C.c_int16),
        ("eng_spd_req_rpm", C.c_uint16),
        ("brk_fric_daNm", C.c_uint16),
        ("eng_on", C.c_uint8),
        ("clutch_closed", C.c_uint8),
        ("energy_mode", C.c_uint8),
        ("work_mode", C.c_uint8),
        ("series_sub", C.c_uint8),
        ("fault_flags", C.c_uint32),
        ("soc_used_c01pct", C.c_uint16),
        ("td_dNm", C.c_int32),
    ]


class RawCalib(C.Structure):
    """Mirror of vcu_calib_t (firmware/vcu_c/core/vcu_calib.h), same order."""

    _fields_ = [
        ("soc_cd_c01pct", C.c_uint16),
        ("soc_cs_c01pct", C.c_uint16),
        ("soc_cs_margin_c01pct", C.c_uint16),
        ("v_clutch_on_c01kmh", C.c_uint16),
        ("v_clutch_off_c01kmh", C.c_uint16),
        ("v_clutch_regen_min_c01kmh", C.c_uint16),
        ("eng_spd_min_rpm", C.c_int16),
        ("eng_spd_max_rpm", C.c_int16),
        ("brk_trq_max_Nm", C.c_int16),
        ("pedal_deadband_pml", C.c_uint16),
        ("td_slew_dNm_per_step", C.c_int16),
        ("regen_v_min_c01kmh", C.c_uint16),
        ("regen_v_full_c01kmh", C.c_uint16),
        ("regen_pedal_fade_start_pml", C.c_uint16),
        ("regen_pedal_fade_end_pml", C.c_uint16),
        ("regen_trq_max_dNm", C.c_int16),
        ("apu_pwr_min_hW", C.c_uint16),
        ("apu_pwr_max_hW", C.c_uint16),
        ("cs_charge_pwr_hW", C.c_uint16),
        ("eta_elec_pct", C.c_uint8),
        ("aux_pwr_hW", C.c_uint16),
        ("rx_timeout_cycles", C.c_uint8),
        ("e2e_max_counter_step", C.c_uint8),
        ("e2e_fault_frames", C.c_uint8),
        ("pedal_both_pml", C.c_uint16),
        ("soc_jump_max_c01pct", C.c_uint16),
        ("soc_jump_confirm_frames", C.c_uint8),
        ("spd_plaus_c01kmh", C.c_uint16),
        ("spd_plaus_steps", C.c_uint8),
        ("charge_spd_max_c01kmh", C.c_uint16),
        ("regen_spd_min_rpm", C.c_int16),
        ("clutch_hold_min_rpm", C.c_int16),
        ("eng_spd_plaus_rpm", C.c_uint16),
        ("eng_spd_plaus_steps", C.c_uint8),
        ("drive_rate_max_dNm_per_step", C.c_int16),
        ("trq_mon_tol_dNm", C.c_uint16),
        ("trq_mon_tol_pct", C.c_uint8),
        ("trq_mon_steps", C.c_uint8),
        ("bms_pwr_tol_hW", C.c_uint16),
        ("bms_pwr_tol_pct", C.c_uint8),
    ]


VCU_TX_MAX = 4  # VCU_TX_QUEUE_LEN


class RawRxStats(C.Structure):
    _fields_ = [("unknown_id", C.c_uint32), ("bad_length", C.c_uint32), ("bad_e2e", C.c_uint32)]


class RawFrame(C.Structure):
    _fields_ = [("id", C.c_uint16), ("dlc", C.c_uint8), ("data", C.c_uint8 * 8)]


# vcu_frame_t: uint16 id, uint8 dlc, uint8 data[8], one byte of padding (checked below).
_FRAME = struct.Struct("<HB8sx")


U16, I16_MIN, I16_MAX = 0xFFFF, -32768, 32767


def _sat(v: int, lo: int, hi: int) -> int:
    return lo if v < lo else hi if v > hi else v


@dataclass
class Inputs:
    """Controller inputs in physical units (defaults: healthy, generous limits)."""

    soc_pct: float = 50.0
    veh_spd_kmh: float = 0.0
    tm_spd_rpm: float = 0.0
    acc_pedal_pct: float = 0.0
    brk_pedal_pct: float = 0.0
    charge_event: bool = False
    # None: an ideal engine speed sensor, filled in by Vcu.step (the shaft's speed with
    # the clutch closed, the APU set-point when running on its own, else 0).
    eng_spd_rpm: float | None = None
    tm_trq_mot_max_Nm: float = 3000.0
    tm_trq_gen_max_Nm: float = 3000.0
    isg_trq_mot_max_Nm: float = 3000.0
    isg_trq_gen_max_Nm: float = 3000.0
    p_dis_max_kW: float = 500.0
    p_chg_max_kW: float = 500.0
    valid: int = SRC_ALL
    # Actual torques the machines report; None: ideal actuators (the last command),
    # filled in by Vcu.step.
    tm_trq_act_Nm: float | None = None
    isg_trq_act_Nm: float | None = None
    eng_trq_act_Nm: float | None = None

    def to_raw(self, raw: RawInputs | None = None) -> RawInputs:
        """The fixed-point inputs: each value rounded to its unit (the field's name
        says it: pml 0.1 %, c01kmh 0.01 km/h, dNm 0.1 Nm, c01pct 0.01 %, hW 0.1 kW) and
        saturated to its C type. (Written out, not table-driven: the rig calls it every
        step.)"""
        r = raw if raw is not None else RawInputs()
        r.valid = self.valid & 0xFFFF
        v = round(self.acc_pedal_pct * 10)
        r.acc_pedal_pml = v if 0 <= v <= U16 else _sat(v, 0, U16)
        v = round(self.brk_pedal_pct * 10)
        r.brk_pedal_pml = v if 0 <= v <= U16 else _sat(v, 0, U16)
        r.charge_event = 1 if self.charge_event else 0
        v = round(self.veh_spd_kmh * 100)
        r.veh_spd_c01kmh = v if 0 <= v <= U16 else _sat(v, 0, U16)
        v = round(self.tm_spd_rpm)
        r.tm_spd_rpm = v if I16_MIN <= v <= I16_MAX else _sat(v, I16_MIN, I16_MAX)
        v = round(self.eng_spd_rpm or 0.0)
        r.eng_spd_rpm = v if I16_MIN <= v <= I16_MAX else _sat(v, I16_MIN, I16_MAX)
        v = round(self.tm_trq_mot_max_Nm * 10)
        r.tm_trq_mot_max_dNm = v if 0 <= v <= U16 else _sat(v, 0, U16)
        v = round(self.tm_trq_gen_max_Nm * 10)
        r.tm_trq_gen_max_dNm = v if 0 <= v <= U16 else _sat(v, 0, U16)
        v = round(self.isg_trq_mot_max_Nm * 10)
        r.isg_trq_mot_max_dNm = v if 0 <= v <= U16 else _sat(v, 0, U16)
        v = round(self.isg_trq_gen_max_Nm * 10)
        r.isg_trq_gen_max_dNm = v if 0 <= v <= U16 else _sat(v, 0, U16)
        v = round(self.soc_pct * 100)
        r.soc_c01pct = v if 0 <= v <= U16 else _sat(v, 0, U16)
        v = round(self.p_dis_max_kW * 10)
        r.p_dis_max_hW = v if 0 <= v <= U16 else _sat(v, 0, U16)
        v = round(self.p_chg_max_kW * 10)
        r.p_chg_max_hW = v if 0 <= v <= U16 else _sat(v, 0, U16)
        act = self.tm_trq_act_Nm
        if act is not None:
            r.tm_trq_act_dNm = _sat(round(act * 10), I16_MIN, I16_MAX)
        act = self.isg_trq_act_Nm
        if act is not None:
            r.isg_trq_act_dNm = _sat(round(act * 10), I16_MIN, I16_MAX)
        act = self.eng_trq_act_Nm
        if act is not None:
            r.eng_trq_act_dNm = _sat(round(act * 10), I16_MIN, I16_MAX)
        return r


_ENERGY = {m.value: m for m in EnergyMode}
_WORK = {m.value: m for m in WorkMode}
_SERIES = {m.value: m for m in SeriesSub}


@dataclass(slots=True)
class Outputs:
    """Controller commands in physical units (torques signed, motoring positive): a
    snapshot of one step's outputs. (Not frozen: a frozen dataclass costs six times as
    much to make, and the rig makes one every step.)"""

    tm_trq_Nm: float
    isg_trq_Nm: float
    eng_trq_Nm: float
    eng_spd_req_rpm: int
    brk_fric_wheel_Nm: float
    eng_on: bool
    clutch_closed: bool
    energy_mode: EnergyMode
    work_mode: WorkMode
    series_sub: SeriesSub
    fault_flags: int
    soc_used_pct: float
    td_Nm: float

    @classmethod
    def from_raw(cls, r: RawOutputs) -> Outputs:
        em, wm, ss = _ENERGY.get(r.energy_mode), _WORK.get(r.work_mode), _SERIES.get(r.series_sub)
        if em is None or wm is None or ss is None:  # not a mode of this binding: ValueError names it
            em, wm, ss = EnergyMode(r.energy_mode), WorkMode(r.work_mode), SeriesSub(r.series_sub)
        return cls(r.tm_trq_dNm / 10, r.isg_trq_dNm / 10, r.eng_trq_dNm / 10, r.eng_spd_req_rpm,
                   r.brk_fric_daNm * 10.0, bool(r.eng_on), bool(r.clutch_closed), em, wm, ss, r.fault_flags,
                   r.soc_used_c01pct / 100, r.td_dNm / 10)


def raw_fields(s: C.Structure) -> dict[str, int]:
    return {name: getattr(s, name) for name, _ in s._fields_}


def load_library(path: Path | str | None = None) -> C.CDLL:
    """The controller library: `path`, else found as pyhil.resources documents
    ($PYHIL_LIBVCU, else build/host/libvcu.so of the checkout)."""
    lib_path = Path(path) if path else resources.library_path()
    via = f" (from ${resources.LIB_ENV})" if not path and os.environ.get(resources.LIB_ENV) else ""
    if not lib_path.is_file():
        raise BindingError(f"{lib_path}{via}: controller library not built; run `make build`")
    try:
        lib = C.CDLL(str(lib_path))
    except OSError as exc:  # not a shared library (a static archive, another architecture)
        raise BindingError(f"{lib_path}{via}: not a loadable controller library ({exc}); "
                           "give the libvcu.so that `make build` builds") from None
    for fn in ("vcu_sizeof_ctx", "vcu_sizeof_inputs", "vcu_sizeof_outputs", "vcu_sizeof_calib"):
        getattr(lib, fn).restype = C.c_uint32
        getattr(lib, fn).argtypes = []
    if C.sizeof(RawFrame) != _FRAME.size:
        raise BindingError("vcu_frame_t layout differs from the binding's packed form")
    for name, mirror in (("inputs", RawInputs), ("outputs", RawOutputs), ("calib", RawCalib)):
        size = getattr(lib, f"vcu_sizeof_{name}")()
        if size != C.sizeof(mirror):
            raise BindingError(
                f"{lib_path}: vcu_{name}_t is {size} bytes, the binding's mirror "
                f"{C.sizeof(mirror)}: rebuild (`make build`) or update pyhil/controller/binding.py"
            )
    lib.vcu_init.argtypes = [C.c_void_p, C.c_void_p]
    lib.vcu_init.restype = C.c_int32
    lib.vcu_step.argtypes = [C.c_void_p, C.POINTER(RawInputs), C.POINTER(RawOutputs)]
    lib.vcu_step.restype = C.c_int32
    lib.vcu_rx_frame.argtypes = [C.c_void_p, C.c_uint32, C.c_char_p, C.c_uint8]
    lib.vcu_rx_frame.restype = C.c_int32
    lib.vcu_task_10ms.argtypes = [C.c_void_p]
    lib.vcu_task_10ms.restype = C.c_int32
    lib.vcu_tick_missed.argtypes = [C.c_void_p, C.c_uint32]
    lib.vcu_tick_missed.restype = C.c_int32
    lib.vcu_tx_pop.argtypes = [C.c_void_p, C.POINTER(RawFrame)]
    lib.vcu_tx_pop.restype = C.c_int32
    lib.vcu_rx_frames.argtypes = [C.c_void_p, C.c_char_p, C.c_uint32]
    lib.vcu_rx_frames.restype = C.c_int32
    lib.vcu_tx_frames.argtypes = [C.c_void_p, C.c_void_p, C.c_uint32]
    lib.vcu_tx_frames.restype = C.c_int32
    lib.vcu_rx_stats.argtypes = [C.c_void_p, C.POINTER(RawRxStats)]
    lib.vcu_rx_stats.restype = C.c_int32
    lib.vcu_last_outputs.argtypes = [C.c_void_p, C.POINTER(RawOutputs)]
    lib.vcu_last_outputs.restype = C.c_int32
    lib.vcu_safety_hits.argtypes = [C.c_void_p, C.POINTER(C.c_uint32), C.c_uint32]
    lib.vcu_safety_hits.restype = C.c_int32
    lib.vcu_calib_defaults.argtypes = []
    lib.vcu_calib_defaults.restype = C.POINTER(RawCalib)
    lib.vcu_calib_check.argtypes = [C.POINTER(RawCalib)]
    lib.vcu_calib_check.restype = C.c_int32
    lib.vcu_calib_problem.argtypes = [C.POINTER(RawCalib)]
    lib.vcu_calib_problem.restype = C.c_char_p
    # the safety layer's hooks on a bare state (tests call them as panda tests its hooks)
    lib.vcu_sizeof_safety.restype = C.c_uint32
    lib.vcu_safety_init.argtypes = [C.c_void_p]
    lib.vcu_safety_rx.argtypes = [C.c_void_p, C.c_void_p, C.POINTER(RawInputs), C.POINTER(C.c_uint32)]
    lib.vcu_safety_rx.restype = C.c_uint16
    lib.vcu_safety_tx.argtypes = [C.c_void_p, C.c_void_p, C.POINTER(RawInputs), C.POINTER(RawOutputs)]
    lib.vcu_safety_rules_hold.argtypes = [C.c_void_p, C.c_void_p, C.POINTER(RawInputs), C.POINTER(RawOutputs)]
    lib.vcu_safety_rules_hold.restype = C.c_uint8
    return lib




class Vcu:
    """One controller instance. Not thread-safe; each instance owns its state.

    `calib` is the calibration handed to vcu_init. The controller checks and keeps its
    own copy (vcu_core.h), so a change of `calib` does nothing until `reset()` passes it
    through vcu_init and its check again."""

    def __init__(self, lib: C.CDLL | None = None, calib: RawCalib | None = None) -> None:
        self._lib = lib if lib is not None else load_library()
        self._ctx = C.create_string_buffer(self._lib.vcu_sizeof_ctx())
        self.calib = RawCalib()
        C.memmove(C.byref(self.calib), self._lib.vcu_calib_defaults(), C.sizeof(RawCalib))
        if calib is not None:
            C.memmove(C.byref(self.calib), C.byref(calib), C.sizeof(RawCalib))
        self._raw_in = RawInputs()
        self._raw_out = RawOutputs()
        self._frame = RawFrame()
        self._txbuf = C.create_string_buffer(C.sizeof(RawFrame) * VCU_TX_MAX)
        self.reset()

    @staticmethod
    def default_calib(lib: C.CDLL | None = None) -> RawCalib:
        lib = lib if lib is not None else load_library()
        out = RawCalib()
        C.memmove(C.byref(out), lib.vcu_calib_defaults(), C.sizeof(RawCalib))
        return out

    def reset(self) -> None:
        """vcu_init: a controller reset (also mid-drive), with `calib` as it is now. A
        calibration that the firmware's check rejects raises BindingError naming the
        broken rule, and leaves the controller refusing every call."""
        self._raw_out = RawOutputs()
        rc = self._lib.vcu_init(self._ctx, C.byref(self.calib))
        if rc != VCU_OK:
            why = self._lib.vcu_calib_problem(C.byref(self.calib)).decode()
            raise BindingError(f"calibration rejected by the controller (code {rc}): {why}")

    def _ok(self, rc: int, call: str) -> int:
        """A negative code from the controller raises: after a refused reset() every
        call is refused (VCU_ERR_STATE), and silence would look like a quiet bus."""
        if rc < 0:
            raise BindingError(f"{call} refused by the controller (code {rc})")
        return rc

    def calib_problem(self, calib: RawCalib) -> str:
        """The first rule `calib` breaks ("" when it passes vcu_calib_check)."""
        return self._lib.vcu_calib_problem(C.byref(calib)).decode()

    def step_raw(self, raw: RawInputs) -> RawOutputs:
        rc = self._lib.vcu_step(self._ctx, C.byref(raw), C.byref(self._raw_out))
        if rc != VCU_OK:  # the rig's hot path: no call unless it failed
            self._ok(rc, "vcu_step")
        return self._raw_out

    def last_raw_outputs(self) -> RawOutputs:
        return self._raw_out

    def last_raw_inputs(self) -> RawInputs:
        """The inputs of the last `step` (with what it filled in)."""
        return self._raw_in

    def step(self, inputs: Inputs) -> Outputs:
        """One step; machines whose actual torque is not given report the last command
        (ideal actuators), and an engine speed not given follows the last clutch and
        APU commands (ideal sensor)."""
        raw = inputs.to_raw(self._raw_in)
        last = self._raw_out
        if inputs.eng_spd_rpm is None:
            raw.eng_spd_rpm = (raw.tm_spd_rpm if last.clutch_closed
                               else min(last.eng_spd_req_rpm, 32767) if last.eng_on else 0)
        if inputs.tm_trq_act_Nm is None:
            raw.tm_trq_act_dNm = last.tm_trq_dNm
        if inputs.isg_trq_act_Nm is None:
            raw.isg_trq_act_dNm = last.isg_trq_dNm
        if inputs.eng_trq_act_Nm is None:
            raw.eng_trq_act_dNm = last.eng_trq_dNm
        return Outputs.from_raw(self.step_raw(raw))

    def tick_missed(self, periods: int) -> int:
        return self._lib.vcu_tick_missed(self._ctx, periods)

    def safety_hits(self) -> dict[str, int]:
        """How often each safety rule changed a command since vcu_init."""
        buf = (C.c_uint32 * len(SAFETY_RULES))()
        n = self._ok(self._lib.vcu_safety_hits(self._ctx, buf, len(SAFETY_RULES)), "vcu_safety_hits")
        return {SAFETY_RULES[i]: int(buf[i]) for i in range(n)}

    def rx_frame(self, frame_id: int, data: bytes) -> None:
        """Hand in one frame; a dropped one is counted (rx_stats), not raised."""
        if self._lib.vcu_rx_frame(self._ctx, frame_id, bytes(data), len(data)) == VCU_ERR_STATE:
            self._ok(VCU_ERR_STATE, "vcu_rx_frame")

    def rx_frames(self, frames: list[tuple[int, bytes]]) -> int:
        """Hand in a block of frames with one call (vcu_rx_frames); how many were
        accepted (the others are counted in rx_stats)."""
        buf = b"".join(_FRAME.pack(fid, len(d), d) for fid, d in frames)
        return self._ok(self._lib.vcu_rx_frames(self._ctx, buf, len(frames)), "vcu_rx_frames")

    def task_10ms_batch(self) -> list[tuple[int, bytes]]:
        """task_10ms, collecting the frames with one call (vcu_tx_frames)."""
        self._ok(self._lib.vcu_task_10ms(self._ctx), "vcu_task_10ms")
        n = self._ok(self._lib.vcu_tx_frames(self._ctx, self._txbuf, VCU_TX_MAX), "vcu_tx_frames")
        raw = self._txbuf.raw
        out = []
        for i in range(n):
            fid, dlc, data = _FRAME.unpack_from(raw, i * _FRAME.size)
            out.append((fid, data[:dlc]))
        return out

    def task_10ms(self) -> list[tuple[int, bytes]]:
        """Run the 10 ms task; return the frames it sends as (id, payload)."""
        self._ok(self._lib.vcu_task_10ms(self._ctx), "vcu_task_10ms")
        out = []
        while self._lib.vcu_tx_pop(self._ctx, C.byref(self._frame)) == 1:
            out.append((self._frame.id, bytes(self._frame.data[: self._frame.dlc])))
        return out


    def rx_stats(self) -> dict[str, int]:
        stats = RawRxStats()
        self._ok(self._lib.vcu_rx_stats(self._ctx, C.byref(stats)), "vcu_rx_stats")
        return raw_fields(stats)

    def last_outputs(self) -> Outputs:
        raw = RawOutputs()
        self._ok(self._lib.vcu_last_outputs(self._ctx, C.byref(raw)), "vcu_last_outputs")
        return Outputs.from_raw(raw)


def calib_field_names() -> list[str]:
    return [f[0] for f in RawCalib._fields_]


__all__ = [
    "BindingError",
    "Inputs",
    "Outputs",
    "RawCalib",
    "RawFrame",
    "RawInputs",
    "RawOutputs",
    "RawRxStats",
    "Vcu",
    "calib_field_names",
    "load_library",
    "raw_fields",
]
