"""The build's firmware check catches what it must: float helpers, heap, OS, recursion."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

CHECK = Path(__file__).resolve().parent.parent / "firmware" / "tools" / "check_core.py"

SNIPPETS = {
    "float": ("int f(double x); int f(double x) { return x > 1.5; }", "floating-point helper"),
    "heap": ("#include <stdlib.h>\nvoid *f(void); void *f(void) { return malloc(4); }", "malloc"),
    "os": ("#include <stdio.h>\nvoid f(void); void f(void) { puts(\"x\"); }", "puts"),
    "recursion": ("int f(int n); int f(int n) { return n ? 1 + f(n - 1) : 0; }", "recursion"),
}


def check(tmp_path: Path, code: str) -> subprocess.CompletedProcess:
    (tmp_path / "x.c").write_text(code + "\n")
    subprocess.run(["gcc", "-O0", "-mgeneral-regs-only", "-fcallgraph-info", "-c", "x.c", "-o", "x.o"],
                   cwd=tmp_path, check=True)
    subprocess.run(["ar", "rcs", "libx.a", "x.o"], cwd=tmp_path, check=True)
    return subprocess.run([sys.executable, str(CHECK), "--lib", str(tmp_path / "libx.a"),
                           "--ci-dir", str(tmp_path)], capture_output=True, text=True)


@pytest.mark.parametrize("kind", SNIPPETS)
def test_detects(tmp_path, kind):
    code, expected = SNIPPETS[kind]
    r = check(tmp_path, code)
    assert r.returncode == 1 and expected in r.stderr


def test_clean_integer_code_passes(tmp_path):
    r = check(tmp_path, "int f(int a, int b); int f(int a, int b) { return a * b + (a >> 2); }")
    assert r.returncode == 0, r.stderr


def test_misra_check_fails_on_a_required_rule(tmp_path):
    """The MISRA gate of make lint: an if-else-if chain without a final else (rule
    15.7, required) fails it; the shipped core passes."""
    import subprocess
    import sys
    from pathlib import Path

    tool = Path(__file__).resolve().parent.parent / "firmware" / "tools" / "misra.py"
    (tmp_path / "gen").mkdir()
    (tmp_path / "bad.c").write_text(
        "#include <stdint.h>\nint32_t f(int32_t x);\nint32_t f(int32_t x)\n{\n    int32_t y = 0;\n"
        "    if (x > 1) {\n        y = 1;\n    } else if (x > 0) {\n        y = 2;\n    }\n    return y;\n}\n")
    r = subprocess.run([sys.executable, str(tool), "--core", str(tmp_path)], capture_output=True, text=True)
    assert r.returncode == 1 and "rule 15.7" in r.stdout, r.stdout + r.stderr
    r = subprocess.run([sys.executable, str(tool)], capture_output=True, text=True)
    assert r.returncode == 0 and "0 required-rule findings" in r.stdout, r.stdout + r.stderr
