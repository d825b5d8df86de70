"""Golden vectors: the controller core on an emulated Cortex-M4 against the host build.

`make mcu-test` runs `pyhil golden`:
1. records the controller's inputs of a closed-loop CCBC (in-process rig, ideal bus),
2. runs them through the host build (build/host/vcu_golden),
3. runs them through the bare-metal image on QEMU's mps2-an386 (semihosting, -icount),
4. compares the outputs bit for bit and reports the cost per step on the target.
File formats: firmware/vcu_c/port/golden/golden_run.c.
"""

from __future__ import annotations

import argparse
import re
import shutil
import struct
import subprocess
import tempfile
from dataclasses import replace
from pathlib import Path

from pyhil.errors import UserError
from pyhil.resources import checkout, program

IN_FMT = struct.Struct("<17H")
OUT_FMT = struct.Struct("<10HIHiI")
OUT_FIELDS = ("tm_trq_dNm", "isg_trq_dNm", "eng_trq_dNm", "eng_spd_req_rpm", "brk_fric_daNm", "eng_on",
              "clutch_closed", "energy_mode", "work_mode", "series_sub", "fault_flags", "soc_used_c01pct",
              "td_dNm")
# The image times a loop of 200,000 instructions with SysTick and prints the ticks;
# with -icount the ratio is fixed (mps2-an386: 25 MHz SysTick, 1 ns per instruction).
CALIB_INSTR = 200_000


class GoldenError(UserError):
    """A golden-vector run cannot be made (a program not built, QEMU missing or failing)."""


def host_runner() -> Path:
    """The host build's golden-vector runner (pyhil.resources: the build directory)."""
    return program("vcu_golden")


def mcu_image() -> Path:
    """The Cortex-M4 image `make cross` builds in the checkout."""
    return checkout() / "build" / "cortex-m4" / "vcu_golden_mcu.elf"


def record_inputs(path: Path, repetitions: int = 1) -> int:
    """Inputs of a closed-loop CCBC run (3x CCBC scenario, one repetition by default)."""
    from pyhil.controller import RawInputs
    from pyhil.rig.cycles import load_cycle
    from pyhil.rig.runner import Loop
    from pyhil.rig.scenario import load_scenario

    sc = load_scenario(checkout() / "scenarios" / "paper_3x_ccbc_10Ah.toml")
    sc = replace(sc, cycle=load_cycle("ccbc").repeated(repetitions))
    names = [f for f, _ in RawInputs._fields_]
    chunks: list[bytes] = []

    def grab(raw: RawInputs) -> None:
        chunks.append(IN_FMT.pack(*(getattr(raw, n) & 0xFFFF for n in names)))

    with tempfile.TemporaryDirectory() as tmp:
        Loop(sc, "ideal").run(Path(tmp), on_inputs=grab)
    path.write_bytes(b"".join(chunks))
    return len(chunks)


def run_host(inputs: Path, out: Path) -> None:
    exe = host_runner()
    if not exe.is_file():
        raise GoldenError(f"{exe}: not built; run `make build`")
    try:
        subprocess.run([str(exe), str(inputs), str(out)], check=True)
    except subprocess.CalledProcessError as exc:
        raise GoldenError(f"{exe} failed (exit {exc.returncode})") from None


def run_mcu(workdir: Path, timeout_s: float = 900.0) -> float:
    """Run the image; returns the measured instructions per SysTick count."""
    qemu = shutil.which("qemu-system-arm")
    if qemu is None:
        raise GoldenError("qemu-system-arm missing: apt-get install qemu-system-arm")
    image = mcu_image()
    if not image.is_file():
        raise GoldenError(f"{image}: not built; run `make cross` (needs gcc-arm-none-eabi, "
                          "libnewlib-arm-none-eabi)")
    cmd = [qemu, "-M", "mps2-an386", "-cpu", "cortex-m4", "-nographic", "-monitor", "none",
           "-serial", "none", "-semihosting-config", "enable=on,target=native",
           "-icount", "shift=0", "-kernel", str(image)]
    try:
        r = subprocess.run(cmd, cwd=workdir, capture_output=True, text=True, timeout=timeout_s)
    except subprocess.TimeoutExpired:
        raise GoldenError(f"the emulated MCU did not finish within {timeout_s:g} s") from None
    if r.returncode != 0 or "golden: done" not in r.stdout + r.stderr:
        raise GoldenError(f"the emulated MCU failed (exit {r.returncode}): {(r.stdout + r.stderr).strip()}")
    m = re.search(r"calib_ticks_200000_instr=(\d+)", r.stdout + r.stderr)
    if not m or int(m.group(1)) == 0:
        raise GoldenError("the emulated MCU printed no timer calibration")
    return CALIB_INSTR / int(m.group(1))


def compare(host_out: Path, mcu_out: Path, instr_per_tick: float) -> dict:
    a, b = host_out.read_bytes(), mcu_out.read_bytes()
    n_a, n_b = len(a) // OUT_FMT.size, len(b) // OUT_FMT.size
    n = min(n_a, n_b)
    cycles = []
    first_diff = None
    for k in range(n):
        ra = OUT_FMT.unpack_from(a, k * OUT_FMT.size)
        rb = OUT_FMT.unpack_from(b, k * OUT_FMT.size)
        if first_diff is None and ra[:-1] != rb[:-1]:
            fields = [f"{name}: host {x} target {y}" for name, x, y in zip(OUT_FIELDS, ra, rb, strict=False) if x != y]
            first_diff = {"step": k, "fields": fields}
        cycles.append(rb[-1] * instr_per_tick)
    return {"steps": n, "host_steps": n_a, "target_steps": n_b, "first_diff": first_diff,
            "instr_mean": sum(cycles) / max(len(cycles), 1), "instr_max": max(cycles, default=0)}


def add_arguments(ap: argparse.ArgumentParser) -> None:
    """`pyhil golden`'s options."""
    ap.add_argument("--dir", type=Path, help="work directory (default: the checkout's build/golden)")
    ap.add_argument("--repetitions", type=int, default=1, help="CCBC repetitions to record (default 1)")


def run(args: argparse.Namespace) -> int:
    """`pyhil golden` (make mcu-test): 0 bit-exact, 1 a difference."""
    d = args.dir or checkout() / "build" / "golden"
    d.mkdir(parents=True, exist_ok=True)
    steps = record_inputs(d / "inputs.bin", args.repetitions)
    run_host(d / "inputs.bin", d / "host_out.bin")
    per_tick = run_mcu(d)
    r = compare(d / "host_out.bin", d / "mcu_out.bin", per_tick)
    r["instr_per_tick"] = per_tick
    if r["host_steps"] != steps or r["target_steps"] != steps:
        print(f"mcu-test: {steps} steps recorded, host gave {r['host_steps']}, target {r['target_steps']}")
        return 1
    if r["first_diff"] is not None:
        print(f"mcu-test: first differing step {r['first_diff']['step']}: {'; '.join(r['first_diff']['fields'])}")
        return 1
    print(f"bit-exact: {steps} steps")
    print(f"cost on the emulated Cortex-M4 (QEMU -icount; SysTick resolution {per_tick:.0f} instructions): "
          f"{r['instr_mean']:.0f} instructions per 10 ms step mean, {r['instr_max']:.0f} worst")
    return 0
