"""Seed corpus for the fuzz harnesses: frames recorded from CCBC runs on the sim bus.

Runs the first 560 s of the CCBC (scenarios/demo_short.toml: past the first stretch
above 42 km/h, where the clutch closes) twice on the simulated bus, once from SoC
65.6 % (EV, then CD) and once from SoC 29 % (CS, engine on), and records every frame
the rig hands to the controller and every 10 ms task. Short windows of that recording
(start-up, regenerative braking, the engine delivering torque, the clutch closing and
opening, the end) are written in the harnesses' input
format (README.md): each frame as "FRAME, sealed, DBC length" with its recorded
payload, a TASK after each 10 ms slot, a HOLD at the end. Sealing by the harness keeps
a mutated payload acceptable to the E2E check; the first two slots of a window lift
the accelerator, since the controller wants to see it released after vcu_init.

    .venv/bin/python firmware/fuzz/gen_seeds.py --out firmware/fuzz/seeds
"""

from __future__ import annotations

import argparse
import tempfile
from dataclasses import replace
from pathlib import Path

from pyhil.can.dbc import load_dbc
from pyhil.controller import load_library
from pyhil.rig.nodes import RIG_MESSAGES
from pyhil.rig.runner import Loop
from pyhil.rig.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[2]
# The harness's selectors 0..8 (fuzz_vcu.c rx_msg[]), in this order.
SELECTORS = ("DRV_Pedal", "CHS_Speed", "TMC_Status", "TMC_Limits", "ISG_Status", "ISG_Limits",
             "ECU_Status", "BMS_Status", "BMS_Limits")
OP_FRAME_SEALED = 0x10
OP_TASK = 0xC0
OP_HOLD_17 = 0xE4  # 1 + 4 * 4 tasks repeating the last frames
WINDOW = 25  # slots per seed: about 1.2 kB, short enough for a fast execution
PTCMD, PEDAL = 0x100, 0x110


def record(soc_pct: float, t_end_s: float) -> list[tuple[list[tuple[int, bytes]], list[tuple[int, bytes]]]]:
    """One run up to t_end_s: per 10 ms slot, the frames in and the frames out."""
    sc = replace(load_scenario(ROOT / "scenarios" / "demo_short.toml"), soc_initial_pct=soc_pct)
    loop = Loop(sc, "sim")
    loop.n_steps = min(loop.n_steps, int(t_end_s * 100))
    vcu = loop.vcu
    slots: list = []
    rx_orig, task_orig = vcu.rx_frames, vcu.task_10ms_batch

    def rx(frames):
        slots.append((list(frames), []))
        rx_orig(frames)

    def task():
        tx = task_orig()
        slots[-1][1].extend(tx)
        return tx

    vcu.rx_frames, vcu.task_10ms_batch = rx, task  # the sim bus calls these per slot
    with tempfile.TemporaryDirectory() as tmp:
        loop.run(Path(tmp))
    return slots


def encode(slots, sel_of: dict[int, int]) -> bytes:
    out = bytearray()
    for k, (frames, _) in enumerate(slots):
        for fid, data in frames:
            data = bytearray(data)
            if fid == PEDAL and k < 2:
                data[0] = 0  # accelerator (10 bits from bit 0) released
                data[1] &= 0xFC
            out.append(OP_FRAME_SEALED | sel_of[fid])
            out += data
        out.append(OP_TASK)
    out.append(OP_HOLD_17)
    return bytes(out)


def first(slots, pred, default: int = 0) -> int:
    for k, s in enumerate(slots):
        if pred(s):
            return k
    return default


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True, help="directory; gets frames/ and calib/")
    args = ap.parse_args()
    assert tuple(RIG_MESSAGES) == SELECTORS, "the rig's messages no longer match the harness's selectors"
    db = load_dbc()
    sel_of = {db.get_message_by_name(n).frame_id: i for i, n in enumerate(SELECTORS)}
    ptcmd = db.get_message_by_frame_id(PTCMD)

    def cmd(slot) -> dict:
        for fid, data in slot[1]:
            if fid == PTCMD:
                return ptcmd.decode(data, decode_choices=False)
        return {}

    def pedal(slot) -> tuple[int, int]:
        for fid, data in slot[0]:
            if fid == PEDAL:
                w = int.from_bytes(data, "little")
                return w & 0x3FF, (w >> 10) & 0x3FF
        return 0, 0

    windows: dict[str, list] = {}
    for tag, soc in (("cd", 65.6), ("cs", 29.0)):
        slots = record(soc, 560.0)
        closed = first(slots, lambda s: cmd(s).get("clutch_req", 0) == 1)
        picks = {
            "start": 0,
            "clutch": closed,
            "clutch_open": closed + first(slots[closed:], lambda s: cmd(s).get("clutch_req", 1) == 0),
            "regen": first(slots, lambda s: cmd(s).get("tm_trq_req_dNm", 0) < 0 and pedal(s)[1] > 0),
            "engine": first(slots, lambda s: cmd(s).get("eng_trq_req_dNm", 0) > 0),
            "end": len(slots) - WINDOW,
        }
        for name, k in picks.items():
            k = max(0, min(k - 10, len(slots) - WINDOW))
            windows[f"ccbc_{tag}_{name}"] = slots[k:k + WINDOW]
    frames_dir, calib_dir = args.out / "frames", args.out / "calib"
    for d in (frames_dir, calib_dir):
        d.mkdir(parents=True, exist_ok=True)
        for old in d.glob("*"):
            old.unlink()
    unique = {}
    for name, win in windows.items():
        data = encode(win, sel_of)
        unique.setdefault(data, name)  # windows that coincide (no clutch in a run) only once
    for data, name in unique.items():
        (frames_dir / name).write_bytes(data)
    # Calibration harness: mode byte 0 (XOR onto the default), a zero calibration image
    # (the default itself), then the first slots of a recorded window as operations.
    calib_size = load_library().vcu_sizeof_calib()
    for name in ("ccbc_cd_start", "ccbc_cs_engine"):
        (calib_dir / name).write_bytes(bytes(1 + calib_size) + encode(windows[name][:12], sel_of))
    print(f"gen_seeds: {len(unique)} frame seeds, 2 calibration seeds in {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
