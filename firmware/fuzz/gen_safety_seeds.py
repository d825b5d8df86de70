"""Seeds for fuzz_safety: hand-written step sequences in its input format (README.md).

Each seed is a short drive the way a sound strategy would propose it: normal driving,
braking (with the both-pedals override), APU charging in series mode, clutched
parallel drive, regenerative braking at the BMS charge limit. fuzz_safety_selftest
requires every seed to pass the oracle clean; the fuzzer starts from them.

    python3 firmware/fuzz/gen_safety_seeds.py --out firmware/fuzz/seeds/safety

The decoding below mirrors decode_step() in fuzz_safety.c; each field is encoded to a
byte that decodes to the value asked for exactly (asserted), so the seeds say what
they mean. Needs nothing beyond the standard library.
"""

from __future__ import annotations

import argparse
import struct
from pathlib import Path

STEP_LEN = 23
SRC = ["PEDAL", "SPEED", "TM", "TM_LIM", "ISG", "ISG_LIM", "ENG", "BMS", "BMS_LIM"]


# --- fuzz_safety.c's decoding of the one-byte fields ---------------------------------
def dec_acc(a: int) -> int:
    if a < 64:
        return 0
    if a < 80:
        return a - 64
    if a < 240:
        return (a - 80) * 1000 // 159
    return 1001 + (a - 240) * 22 // 15


def dec_brk(b: int) -> int:
    if b < 160:
        return 0
    if b < 176:
        return b - 160
    if b < 252:
        return (b - 176) * 1000 // 75
    return 1001 + (b - 252) * 7


def dec_bms(b: int) -> int:
    return 0 if b < 16 else (b - 16) * 13


def byte_for(dec, value: int, what: str) -> int:
    for b in range(256):
        if dec(b) == value:
            return b
    raise ValueError(f"{what} {value} has no exact encoding")


def step(*, acc=0, brk=0, tm_spd=0, eng_spd="shaft", lost=(), tm_lim=(12960, 12960), isg_lim=(6000, 6000),
         bms=(2002, 1495), tm=0, isg=0, eng=0, req=0, fric=0, eng_on=0, clutch=0, safe_stop=False) -> bytes:
    """One step. eng_spd: "shaft" (the ECU reports the shaft's speed) or rpm (0..3200);
    req: "eng" (the set-point is the ECU's speed) or rpm (a multiple of 25)."""
    if not lost:
        ctl = 0
    else:
        assert len(lost) == 1, "one source lost at a time in the seeds"
        ctl = 7 | (SRC.index(lost[0]) << 3)
    assert -800 <= tm_spd <= 3200 and -16000 <= tm <= 16000 and -8000 <= isg <= 8000 and -2000 <= eng <= 9000
    e = 0 if eng_spd == "shaft" else 0x8000 | eng_spd
    assert eng_spd == "shaft" or 0 <= eng_spd <= 3200
    for v, scale in ((tm_lim[0], 120), (tm_lim[1], 120), (isg_lim[0], 30), (isg_lim[1], 30)):
        assert v % scale == 0 and v // scale < 256, f"limit {v} is not a multiple of {scale}"
    if req == "eng":
        r = 64
    else:
        assert req == 0 or (req % 25 == 0 and req // 25 < 128), f"set-point {req}"
        r = 0 if req == 0 else 128 + req // 25
    assert fric == 0 or (fric % 60 == 0 and fric // 60 < 64), f"friction {fric}"
    f = 0 if fric == 0 else 192 + fric // 60
    flags = (eng_on & 1) | ((clutch & 1) << 1) | (0x3C if safe_stop else 0)
    out = bytes([ctl, byte_for(dec_acc, acc, "acc"), byte_for(dec_brk, brk, "brk")])
    out += struct.pack("<hH", tm_spd, e)
    out += bytes([tm_lim[0] // 120, tm_lim[1] // 120, isg_lim[0] // 30, isg_lim[1] // 30,
                  byte_for(dec_bms, bms[0], "p_dis"), byte_for(dec_bms, bms[1], "p_chg"), 0])
    out += struct.pack("<hhh", tm, isg, eng)
    out += bytes([r, f, flags])
    assert len(out) == STEP_LEN
    return out


def seed(steps: list[bytes], implicit_release: bool = True) -> bytes:
    """Header 0: the harness runs a released, all-fresh step first; 0x0F: it does not."""
    return bytes([0x00 if implicit_release else 0x0F]) + b"".join(steps)


# acc values with an exact encoding: 0..15, and (a - 80) * 1000 // 159 for a in 80..239
ACC_LIGHT, ACC_MID = dec_acc(128), dec_acc(160)  # 301, 503 pml
BRK_LIGHT, BRK_MID = dec_brk(191), dec_brk(206)  # 200, 400 pml


def normal_driving() -> bytes:
    """From init (no implicit release): the accelerator pressed is ignored until it is
    released; then an EV drive-away, the torque rising 100 Nm per step (below R8's 150),
    cruising and lifting off; one TMC_Limits frame lost on the way."""
    s = [step(acc=ACC_LIGHT, tm=2000), step(acc=0), step(acc=0)]
    spd = 0
    for k in range(1, 9):
        spd += 40
        s.append(step(acc=ACC_MID, tm_spd=spd, tm=1000 * k))
    for _ in range(4):
        spd += 60
        s.append(step(acc=ACC_MID, tm_spd=spd, tm=8000))
    s.append(step(acc=ACC_MID, tm_spd=spd, tm=8000, lost=("TM_LIM",)))  # no torque, then the release
    s.append(step(acc=0, tm_spd=spd, tm=0))
    for k in range(1, 5):
        s.append(step(acc=ACC_LIGHT, tm_spd=spd, tm=1000 * k))
    for k in range(3, -1, -1):
        s.append(step(acc=0, tm_spd=spd, tm=1000 * k))
    return seed(s, implicit_release=False)


def braking() -> bytes:
    """Regenerative braking from 1500 rpm with the friction brake taking the rest, down
    to standstill (no regeneration at 30 rpm and below); then both pedals (override)."""
    s = []
    spd = 1500
    while spd > 0:
        regen = -3000 if spd > 300 else (-1000 if spd > 30 else 0)
        demand = BRK_MID * 67  # dNm at the shaft
        fric = ((demand + regen) * 533 // 10000) // 60 * 60  # under the need: the layer adds
        s.append(step(brk=BRK_MID, tm_spd=spd, tm=regen, fric=fric))
        spd = max(spd - 120, 0)
    s.append(step(brk=BRK_MID, tm_spd=0, fric=0))
    s.append(step(acc=0, brk=0, tm_spd=0))
    # drive away, then both pedals: the override cuts the drive until a release
    for k in range(1, 5):
        s.append(step(acc=ACC_LIGHT, tm_spd=20 * k, tm=1000 * k))
    s.append(step(acc=ACC_LIGHT, brk=BRK_LIGHT, tm_spd=100, tm=4000))
    s.append(step(acc=ACC_LIGHT, brk=0, tm_spd=100, tm=4000))  # still held: the accelerator is pressed
    s.append(step(acc=0, brk=0, tm_spd=100, tm=0))
    s.append(step(acc=ACC_LIGHT, tm_spd=100, tm=1000))
    return seed(s)


def apu_charging() -> bytes:
    """Series mode at 20 km/h: the ISG cranks the engine to its set-point, the engine
    then gives torque the ISG absorbs (charging) while the drive motor drives."""
    s = []
    shaft = 600
    for n, isg in ((300, 600), (800, 600), (1100, 300)):  # cranking: ISG motoring, no fuel
        s.append(step(acc=ACC_LIGHT, tm_spd=shaft, eng_spd=n, tm=1500, isg=isg, eng_on=1, req=1300))
    for k in range(1, 8):
        t = 400 * k
        s.append(step(acc=ACC_LIGHT, tm_spd=shaft, eng_spd=1300, tm=1500, isg=-t, eng=t, eng_on=1, req="eng"))
    for _ in range(6):
        s.append(step(acc=ACC_LIGHT, tm_spd=shaft, eng_spd=1300, tm=1500, isg=-2800, eng=2800, eng_on=1, req="eng"))
    s.append(step(acc=ACC_LIGHT, tm_spd=shaft, eng_spd=1300, tm=1500, isg=0, eng=0, eng_on=0))
    s.append(step(acc=ACC_LIGHT, tm_spd=shaft, eng_spd=900, tm=1500))
    return seed(s)


def clutched_parallel() -> bytes:
    """Above 42 km/h: the clutch closes at 1500 rpm with the engine at the shaft's speed;
    engine and drive motor share the drive, the torque at the wheels rising within the
    rate; the ISG charges a little; then lifting off and the clutch opening."""
    s = []
    shaft = 1500
    s.append(step(acc=ACC_MID, tm_spd=shaft, tm=3000, eng_on=1, req="eng"))
    s.append(step(acc=ACC_MID, tm_spd=shaft, tm=3000, eng_on=1, clutch=1))
    for k in range(1, 6):
        s.append(step(acc=ACC_MID, tm_spd=shaft, tm=3000, eng=1000 * k, isg=-200, eng_on=1, clutch=1))
        shaft += 15
    for _ in range(6):
        s.append(step(acc=ACC_MID, tm_spd=shaft, tm=2000, eng=5000, isg=-500, eng_on=1, clutch=1))
        shaft += 15
    s.append(step(acc=0, tm_spd=shaft, tm=0, eng=0, isg=0, eng_on=1, clutch=1))
    s.append(step(acc=0, tm_spd=shaft, tm=-1000, eng=0, isg=0, eng_on=0, clutch=1))
    s.append(step(acc=0, tm_spd=shaft, tm=0, eng_on=0, clutch=0))
    return seed(s)


def regen_at_charge_limit() -> bytes:
    """Braking at 2000 rpm with the battery taking only 10 kW (+3 kW auxiliary): the
    layer trims the regeneration to the charge limit and the friction brake covers the
    pedal; then BMS_Limits lost (no charge allowance at all) and back."""
    s = []
    for k in range(12):
        spd = 2000 - 30 * k
        lost = ("BMS_LIM",) if k in (6, 7) else ()
        s.append(step(brk=BRK_LIGHT, tm_spd=spd, tm=-6000, bms=(2002, 104), lost=lost, fric=240))
    s.append(step(brk=0, tm_spd=1640, bms=(2002, 104)))
    return seed(s)


SEEDS = {
    "normal_driving": normal_driving,
    "braking": braking,
    "apu_charging": apu_charging,
    "clutched_parallel": clutched_parallel,
    "regen_at_charge_limit": regen_at_charge_limit,
}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True, help="directory (firmware/fuzz/seeds/safety)")
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    for name, make in SEEDS.items():
        data = make()
        assert (len(data) - 1) % STEP_LEN == 0
        (args.out / name).write_bytes(data)
    print(f"gen_safety_seeds: {len(SEEDS)} seeds in {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
