"""`pyhil bench` (make bench): instructions per 10 ms controller step (callgrind) and ARM sizes.

Instructions are counted, not timed, so the figure repeats on any x86-64 machine for
the same binary and input sequence (the demo's recorded inputs).
"""

from __future__ import annotations

import re
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

from pyhil.errors import UserError
from pyhil.resources import checkout, program
from pyhil.tools.demo import run as run_demo

GOAL_INSTR_PER_STEP = 3000


def callgrind_per_step(replay: Path, inputs: Path) -> tuple[float, int]:
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "cg.out"
        subprocess.run(
            ["valgrind", "--tool=callgrind", "--toggle-collect=vcu_step", f"--callgrind-out-file={out}",
             str(replay), str(inputs)],
            check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )
        m = re.search(r"^(?:summary|totals):\s*(\d+)", out.read_text(), re.M)
        if not m:
            raise RuntimeError("callgrind wrote no totals")
        steps = sum(1 for _ in inputs.open()) - 1
        return int(m.group(1)) / steps, steps


def arm_sizes(cpu: str) -> tuple[int, int, int] | None:
    lib = checkout() / "build" / cpu / "libvcu_core.a"
    if not lib.is_file() or not shutil.which("arm-none-eabi-size"):
        return None
    out = subprocess.run(["arm-none-eabi-size", "-t", str(lib)], check=True, capture_output=True, text=True)
    text, data, bss = out.stdout.strip().splitlines()[-1].split()[:3]
    return int(text), int(data), int(bss)


def reference_loop_s() -> float:
    """Wall seconds of 10 M Python additions, best of three: the rig is pure Python, so
    its speed scales with this on a given machine (figures of two machines, or of one
    shared machine at two times, compare through it)."""
    best = float("inf")
    for _ in range(3):
        t0 = time.perf_counter()
        total = 0
        for i in range(10_000_000):
            total += i
        best = min(best, time.perf_counter() - t0)
    return best


def rig_wall_s(bus: str) -> float:
    """Wall seconds of one closed-loop CCBC, best of three (no report, no progress bar)."""
    from dataclasses import replace

    from pyhil.rig.cycles import load_cycle
    from pyhil.rig.runner import Loop
    from pyhil.rig.scenario import load_scenario

    sc = replace(load_scenario(checkout() / "scenarios" / "paper_3x_ccbc_10Ah.toml"), cycle=load_cycle("ccbc"))
    best = float("inf")
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(3):
            best = min(best, Loop(sc, bus).run(Path(tmp)).summary["wall_s"])
    return best


def hil_figures() -> None:
    """Lockstep speed over python-can here (virtual bus; vcan0 where the kernel has it) and
    the figures of the last `make hil` (in the VM on machines without vcan)."""
    import json
    import subprocess as sp
    from dataclasses import replace

    from pyhil.rig.runner import Loop
    from pyhil.rig.scenario import load_scenario

    sc = load_scenario(checkout() / "scenarios" / "hil_regression.toml")
    has_vcan = sp.run(["ip", "link", "show", "vcan0"], capture_output=True).returncode == 0
    bus = "socketcan:vcan0" if has_vcan else "virtual:bench"
    with tempfile.TemporaryDirectory() as tmp:
        s = Loop(replace(sc), bus).run(Path(tmp)).summary
    print(f"lockstep over python-can {bus}, natively: {s['sim_s'] / s['wall_s']:.1f}x real time "
          f"({'vcan0' if has_vcan else 'no vcan on this kernel; the virtual bus instead'})")
    checks = checkout() / "results" / "hil" / "hil_checks.json"
    c = json.loads(checks.read_text()) if checks.is_file() else {}
    if "lockstep" in c and "realtime" in c:
        rt = c["realtime"]
        print(f"last make hil on {c['iface']}: lockstep {c['lockstep']['lockstep_speed_x']}x real time; realtime "
              f"period error p50 {rt['period_err_p50_us']} us, p99 {rt['period_err_p99_us']} us, "
              f"max {rt['period_err_max_us']} us, overruns {rt['overruns']} ({checks})")
    else:
        print("no full make hil results yet: run `make hil` for lockstep speed on vcan and realtime period error")


def add_arguments(ap) -> None:
    """`pyhil bench` has no options."""


def run(args=None) -> int:
    """`pyhil bench` (make bench): the figures, printed."""
    build = checkout() / "build"
    if not shutil.which("valgrind"):
        raise UserError("bench: valgrind missing: apt-get install valgrind")
    inputs = build / "demo_inputs.csv"
    run_demo(record=inputs, echo=lambda *_: None)
    per_step, steps = callgrind_per_step(program("vcu_replay"), inputs)
    verdict = "ok" if per_step <= GOAL_INSTR_PER_STEP else "OVER GOAL"
    print(f"vcu_step, x86-64 -O2: {per_step:.0f} instructions per 10 ms step "
          f"(mean over {steps} demo steps; goal <= {GOAL_INSTR_PER_STEP}: {verdict})")
    ref = reference_loop_s()
    print(f"python reference: 10 M additions in {ref:.2f} s (best of three; the rig's speed scales with it)")
    for bus, goal in (("ideal", 1000), ("sim", 200)):
        wall = rig_wall_s(bus)
        speed = 1313.0 / wall
        print(f"rig, {bus:5s} bus: {wall:.2f} s wall per simulated CCBC (1313 s): {speed:.0f}x real time "
              f"(goal >= {goal}x: {'ok' if speed >= goal else 'BELOW GOAL'})")
    hil_figures()
    try:
        from pyhil.tools import golden

        d = build / "golden"
        d.mkdir(parents=True, exist_ok=True)
        golden.record_inputs(d / "inputs.bin")
        per_tick = golden.run_mcu(d)
        golden.run_host(d / "inputs.bin", d / "host_out.bin")
        r = golden.compare(d / "host_out.bin", d / "mcu_out.bin", per_tick)
        print(f"core on the emulated Cortex-M4 (QEMU -icount, resolution {per_tick:.0f}): "
              f"{r['instr_mean']:.0f} instructions per step mean, {r['instr_max']:.0f} worst "
              f"over {r['steps']} CCBC steps")
    except (golden.GoldenError, OSError, subprocess.SubprocessError) as exc:
        print(f"core on the emulated Cortex-M4: not measured: {exc}")
    for cpu in ("cortex-m4", "cortex-m0plus"):
        sizes = arm_sizes(cpu)
        if sizes:
            print(f"core on {cpu}: .text {sizes[0]} B, .data {sizes[1]} B, .bss {sizes[2]} B")
    return 0
