"""Did the controller do what a scenario's `[fault.expect]` says? Recorded from the run.

Per 10 ms slot the rig records the controller's fault flags (in-process: read from the
controller every task; over CAN: from VCU_Status, every 100 ms), the commands of the
task, what the actuator nodes acted on and whether the driver's node delivered a
released accelerator. After the run, `FaultRecorder.verdicts` checks each fault:

- detected: every flag of `detect_flags` set within `detect_within_ms` of the fault's
  start (time to the end of the task whose outputs carry them; over CAN the
  VCU_Status period, less one task, is allowed on top);
- reaction (optional), from the documented detection time to the fault's end:
  `safe_stop` all torque 0, engine off, clutch open; `electric_only` engine and ISG
  0, engine off, clutch open; `no_drive` no positive drive torque; `none`;
- tolerated: no flag appears from the start to 200 ms after the end;
- plant_torque_zero: the actuator nodes act on zero torque (engine off, clutch open)
  within `plant_torque_zero_within_ms` of the fault's start, and stay there until it ends;
- release: no positive drive torque from the detection time until, after the fault's
  end, a pedal frame shows the accelerator released (`recovery_needs_release`);
- recovered: the flags clear within `recover_within_ms` of the fault's end (of that
  release, when one is needed);
- drive resumes: positive drive torque within `drive_resumes_within_s` of the fault's
  end (of the release, when one is needed; for a permanent fault: of the detection
  time, driving goes on).
"""

from __future__ import annotations

import math
from array import array
from dataclasses import dataclass

from pyhil.plant.powertrain import Commands
from pyhil.rig.faultinject import slot_of
from pyhil.rig.faultspec import FaultSpec
from pyhil.rig.safety_monitor import TOL_NM, CommandSample

STEP_MS = 10
TOLERATED_AFTER_MS = 200


def drive_positive(c: CommandSample) -> bool:
    return c.tm_Nm > TOL_NM or (c.clutch and c.eng_Nm + c.isg_Nm > TOL_NM)


def applied_zero(cmd: Commands) -> bool:
    return (abs(cmd.tm_trq_Nm) <= TOL_NM and abs(cmd.isg_trq_Nm) <= TOL_NM and abs(cmd.eng_trq_Nm) <= TOL_NM
            and not cmd.eng_on and not cmd.clutch)


# Per slot, what a command did (bits): 1 there was one, 2 positive drive torque,
# 4 all torque zero + engine off + clutch open, 8 engine and ISG zero, engine off,
# clutch open; 16 the nodes acted on zero; 32 a released-accelerator pedal frame.
HAS, DRIVE, ALL_ZERO, NO_ENGINE, NODES_ZERO, RELEASED = 1, 2, 4, 8, 16, 32
REACTION_BITS = {"safe_stop": ALL_ZERO, "electric_only": NO_ENGINE}


@dataclass(frozen=True)
class FlagSource:
    """Where the flags come from: every task (in-process) or VCU_Status."""

    period_ms: int
    name: str


IN_PROCESS = FlagSource(10, "controller, every task")
STATUS_FRAME = FlagSource(100, "VCU_Status (100 ms)")


class FaultRecorder:
    def __init__(self, faults: tuple[FaultSpec, ...], source: FlagSource) -> None:
        self.faults = faults
        self.source = source
        self.bits = array("B")
        self.flag_k = array("l")
        self.flag_v = array("L")

    def step(self, k: int, c: CommandSample | None, applied: Commands, released: bool) -> None:
        b = 0
        if c is not None:
            b = HAS
            if drive_positive(c):
                b |= DRIVE
            no_eng = abs(c.eng_Nm) <= TOL_NM and abs(c.isg_Nm) <= TOL_NM and not c.eng_on and not c.clutch
            if no_eng:
                b |= NO_ENGINE
                if abs(c.tm_Nm) <= TOL_NM:
                    b |= ALL_ZERO
        if applied_zero(applied):
            b |= NODES_ZERO
        if released:
            b |= RELEASED
        while len(self.bits) < k:
            self.bits.append(0)
        self.bits.append(b)

    def flags(self, k: int, flags: int) -> None:
        """The controller's flags as of task k."""
        self.flag_k.append(k)
        self.flag_v.append(flags & 0xFFFFFFFF)

    # -- evaluation ---------------------------------------------------------------

    def _first_flag(self, k_from: int, test) -> int | None:
        for k, f in zip(self.flag_k, self.flag_v, strict=True):
            if k >= k_from and test(f):
                return k
        return None

    def _first_bits(self, k_from: int, k_to: int, mask: int, want: bool = True) -> int | None:
        bits = self.bits
        for k in range(max(k_from, 0), min(k_to, len(bits))):
            if bool(bits[k] & mask) == want:
                return k
        return None

    def verdicts(self) -> list[dict]:
        return [self._verdict(f) for f in self.faults if not f.expect.empty]

    def _verdict(self, f: FaultSpec) -> dict:
        e = f.expect
        n = len(self.bits)
        k0 = slot_of(f.start_s)
        k_end = n if f.end_s is None else min(slot_of(f.end_s), n)
        slack = self.source.period_ms - STEP_MS
        checks: dict[str, dict] = {}
        mask = e.detect_mask
        k_react = k0 + math.ceil((e.detect_within_ms or 0.0) / STEP_MS)
        if mask:
            kd = self._first_flag(k0, lambda fl: fl & mask == mask)
            latency = None if kd is None else (kd + 1 - k0) * STEP_MS
            checks["detected"] = {"pass": latency is not None and latency <= e.detect_within_ms + slack,
                                  "flags": list(e.detect_flags), "latency_ms": latency,
                                  "limit_ms": e.detect_within_ms, "allowance_ms": slack}
        if e.reaction is not None and e.reaction != "none":
            bad = self._reaction_breach(e.reaction, k_react, k_end)
            checks["reaction"] = {"pass": bad is None, "reaction": e.reaction,
                                  "from_s": round(k_react * 0.01, 2), "to_s": round(k_end * 0.01, 2),
                                  "first_breach_s": None if bad is None else round(bad * 0.01, 2)}
        if e.tolerated:
            base = self._flags_before(k0)
            k_stop = k_end + TOLERATED_AFTER_MS // STEP_MS
            kf = self._first_flag(k0, lambda fl: fl & ~base != 0)
            seen = kf is not None and kf < k_stop
            checks["tolerated"] = {"pass": not seen, "first_flag_s": round(kf * 0.01, 2) if seen else None}
        if e.plant_torque_zero_within_ms is not None:
            kz = self._first_bits(k0, k_end, NODES_ZERO)
            latency = None if kz is None else (kz - k0) * STEP_MS
            back = None if kz is None else self._first_bits(kz, k_end, NODES_ZERO, want=False)
            checks["plant_torque_zero"] = {
                "pass": latency is not None and latency <= e.plant_torque_zero_within_ms and back is None,
                "latency_ms": latency, "limit_ms": e.plant_torque_zero_within_ms,
                "torque_again_s": None if back is None else round(back * 0.01, 2)}
        k_release = None
        if e.recovery_needs_release:
            k_release = self._first_bits(k_end, n, RELEASED)
            stop = n if k_release is None else k_release
            kd = self._first_bits(k_react, stop, DRIVE)
            checks["release"] = {"pass": kd is None,
                                 "released_s": None if k_release is None else round(k_release * 0.01, 2),
                                 "drive_before_release_s": None if kd is None else round(kd * 0.01, 2)}
        # Recovery and driving again count from the fault's end, or from the release
        # it needs; for a permanent fault driving goes on from the detection time.
        k_ref = k_release if k_release is not None else k_end if f.end_s is not None else k_react
        if e.recovers:
            checks["recovered"] = self._recovered(f, mask, k_ref, slack)
        if e.drive_resumes_within_s is not None:
            kr = self._first_bits(k_ref, n, DRIVE)
            after = None if kr is None else round((kr - k_ref) * 0.01, 2)
            checks["drive_resumes"] = {"pass": after is not None and after <= e.drive_resumes_within_s,
                                       "from_s": round(k_ref * 0.01, 2), "after_s": after,
                                       "limit_s": e.drive_resumes_within_s}
        return {"fault": f.label, "kind": f.kind, "target": f.target, "start_s": f.start_s, "end_s": f.end_s,
                "flag_source": self.source.name, "checks": checks,
                "pass": all(c["pass"] for c in checks.values())}

    def _flags_before(self, k0: int) -> int:
        base = 0
        for k, fl in zip(self.flag_k, self.flag_v, strict=True):
            if k >= k0:
                break
            base = fl
        return base

    def _reaction_breach(self, reaction: str, k_from: int, k_to: int) -> int | None:
        bits = self.bits
        for k in range(k_from, min(k_to, len(bits))):
            b = bits[k]
            if not b & HAS:
                continue
            if reaction == "no_drive":
                if b & DRIVE:
                    return k
            elif not b & REACTION_BITS[reaction]:
                return k
        return None

    def _recovered(self, f: FaultSpec, mask: int, k_ref: int, slack: int) -> dict:
        e = f.expect
        if f.end_s is None:
            return {"pass": False, "why": "the fault is permanent"}
        if mask:
            def clear(fl: int) -> bool:
                return fl & mask == 0
        else:
            base = self._flags_before(slot_of(f.start_s))

            def clear(fl: int) -> bool:
                return fl & ~base == 0
        kc = self._first_flag(k_ref, clear)
        latency = None if kc is None else (kc + 1 - k_ref) * STEP_MS
        return {"pass": latency is not None and latency <= e.recover_within_ms + slack,
                "from_s": round(k_ref * 0.01, 2), "latency_ms": latency, "limit_ms": e.recover_within_ms,
                "allowance_ms": slack}
