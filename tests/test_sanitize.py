"""The sanitizer build is what it claims: `make sanitize` runs the suite against an
ASan + UBSan libvcu.so, and these tests prove that build reports, rather than trusting
a flag. Under `make sanitize` (PYHIL_EXPECT_SANITIZERS=1) they must pass; against the
normal library they are skipped.

Each deliberate bug is a misuse of the public API that the core's own code then
commits (the core itself must have none): the child process has to die with the
sanitizer's report, not just misbehave.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from pyhil.resources import library_path

LIB = library_path()
EXPECTED = os.environ.get("PYHIL_EXPECT_SANITIZERS") == "1"


def undefined_symbols(lib: Path) -> set[str]:
    out = subprocess.run(["nm", "-D", "--undefined-only", str(lib)], capture_output=True, text=True, check=True)
    return {line.split()[-1] for line in out.stdout.splitlines() if line.strip()}


def instrumented(lib: Path) -> bool:
    if not lib.is_file():
        return False
    syms = undefined_symbols(lib)
    return any(s.startswith("__asan_report_") for s in syms) and any(s.startswith("__ubsan_handle_") for s in syms)


needs_sanitizers = pytest.mark.skipif(
    not EXPECTED and not instrumented(LIB), reason="libvcu.so is not the sanitizer build (make sanitize)")


def test_expected_sanitizer_build_is_instrumented():
    """`make sanitize` must really load an ASan + UBSan library, or the suite proves nothing."""
    if not EXPECTED:
        pytest.skip("not under make sanitize")
    assert instrumented(LIB), f"{LIB} has no ASan/UBSan instrumentation"
    assert "libasan" in os.environ.get("LD_PRELOAD", ""), "the ASan runtime must be preloaded"


def run_child(code: str) -> subprocess.CompletedProcess:
    """A Python child with the same library and sanitizer environment."""
    env = dict(os.environ, PYHIL_LIBVCU=str(LIB))
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=60)


PRELUDE = """
import ctypes as C
from pyhil.controller import load_library
lib = load_library()
ctx = C.create_string_buffer(lib.vcu_sizeof_ctx())
assert lib.vcu_init(ctx, None) == 0
libc = C.CDLL(None)
libc.malloc.restype = C.c_void_p
libc.malloc.argtypes = [C.c_size_t]
"""


@needs_sanitizers
def test_asan_reports_a_heap_overflow_in_the_core():
    # DRV_Pedal has 5 bytes; the caller's buffer holds 2 (malloc: ASan's redzone
    # follows it). vcu_rx_frame copies dlc bytes: a read past the end, in the core.
    r = run_child(PRELUDE + """
buf = libc.malloc(2)
lib.vcu_rx_frame.argtypes = [C.c_void_p, C.c_uint32, C.c_void_p, C.c_uint8]
lib.vcu_rx_frame(ctx, 0x110, buf, 5)
print("not caught")
""")
    assert r.returncode != 0, r.stdout + r.stderr
    assert "heap-buffer-overflow" in r.stderr, r.stderr[-2000:]
    assert "vcu_rx_frame" in r.stderr  # the report points into the core
    assert "not caught" not in r.stdout


@needs_sanitizers
def test_ubsan_reports_a_misaligned_input_and_stops():
    # vcu_inputs_t has 16-bit members: one byte off is a misaligned access in vcu_step,
    # which UBSan reports; -fno-sanitize-recover makes the report fatal.
    r = run_child(PRELUDE + """
size = lib.vcu_sizeof_inputs()
raw = libc.malloc(2 * size + 16)
ins = raw + 1
out = C.create_string_buffer(lib.vcu_sizeof_outputs())
C.memset(ins, 0, size)
lib.vcu_step.argtypes = [C.c_void_p, C.c_void_p, C.c_void_p]
lib.vcu_step(ctx, ins, out)
print("not caught")
""")
    assert r.returncode != 0, r.stdout + r.stderr
    assert "runtime error" in r.stderr and "misaligned" in r.stderr, r.stderr[-2000:]
    assert "not caught" not in r.stdout


@needs_sanitizers
def test_the_correct_calls_stay_quiet():
    """The same calls done right run clean: the two reports above come from the bugs."""
    r = run_child(PRELUDE + """
buf = libc.malloc(5)
C.memset(buf, 0, 5)
lib.vcu_rx_frame.argtypes = [C.c_void_p, C.c_uint32, C.c_void_p, C.c_uint8]
lib.vcu_rx_frame(ctx, 0x110, buf, 5)
size = lib.vcu_sizeof_inputs()
raw = libc.malloc(size + 16)
C.memset(raw, 0, size)
out = C.create_string_buffer(lib.vcu_sizeof_outputs())
lib.vcu_step.argtypes = [C.c_void_p, C.c_void_p, C.c_void_p]
assert lib.vcu_step(ctx, raw, out) == 0
print("clean")
""")
    assert r.returncode == 0, r.stderr[-2000:]
    assert "clean" in r.stdout
