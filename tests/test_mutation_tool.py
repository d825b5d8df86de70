"""The mutation tool itself (make mutation, pyhil/tools/mutation.py): operators on a tiny C
snippet, comments/strings/preprocessor lines untouched, and a tiny library whose mutants
are built and tested the way the sweep does it (no Dask, no full sweep)."""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import pytest

from pyhil.tools.cmutate import OPERATORS, Mutant, find_mutants, tokenize
from pyhil.tools.mutation import (
    CompileStep,
    Config,
    Job,
    MutationError,
    Planned,
    Recipe,
    first_failure,
    load_config,
    pytest_argv,
    run_mutant,
    sample,
)

ROOT = Path(__file__).resolve().parent.parent

SNIPPET = r"""#include <stdint.h>
#define LIMIT(x) ((x) < 10 ? (x) : 10) /* a macro: not mutated */
/* if (a < b && c) { return 1u; } */
static const uint8_t table[3] = {1u, 2u, 3u};

static uint8_t above(int32_t x, int32_t limit)
{
    const char *msg = "x < limit || x + 1"; // nor is this: x >= 2
    (void)msg;
    return (uint8_t)(x >= limit);
}

int32_t step(int32_t acc, int32_t x);
int32_t step(int32_t acc, int32_t x)
{
    uint8_t buf[4] = {0};
    if ((above(x, 5) != 0u) && (x < 100)) {
        acc += x - 1;
    }
    acc = acc + (int32_t)buf[0];
    return acc;
}
"""


def mutants_of(src: str) -> set[tuple[str, str, str]]:
    return {(m.operator, " ".join(m.original.split()), m.replacement) for m in find_mutants(src, "s.c")}


def test_operators_on_a_snippet():
    got = mutants_of(SNIPPET)
    expected = {
        ("ror-boundary", ">=", ">"), ("ror-negate", ">=", "<"),  # x >= limit
        ("ror-negate", "!=", "=="), ("boundary", "0u", "1u"),  # above(...) != 0u
        ("constant", "5", "6"),  # a call argument, not next to the comparison
        ("ror-boundary", "<", "<="), ("ror-negate", "<", ">="),  # x < 100
        ("boundary", "100", "101"), ("boundary", "100", "99"),
        ("logical", "&&", "||"),
        ("arithmetic", "+=", "-="), ("arithmetic", "-", "+"), ("arithmetic", "+", "-"),
        ("constant", "1", "0"),  # x - 1
        ("stmt-delete", "acc += x - 1;", ";"), ("stmt-delete", "acc = acc + (int32_t)buf[0];", ";"),
        ("constant", "0", "1"),  # buf[0], {0}
        ("return", "(uint8_t)(x >= limit)", "(uint8_t)(((uint8_t)(x >= limit)) == 0)"),
        ("condition", "(above(x, 5) != 0u) && (x < 100)", "1"),
        ("condition", "(above(x, 5) != 0u) && (x < 100)", "0"),
    }
    missing = expected - got
    assert not missing, f"missing {missing}"
    # Not mutated: the array size in a declaration, the casts' signs, the int32_t return.
    assert ("constant", "4", "5") not in got
    assert not any(op == "return" and "acc" in orig for op, orig, _ in got)
    assert {op for op, _, _ in got} <= set(OPERATORS)


def test_comments_strings_preprocessor_and_tables_are_not_mutated():
    ms = find_mutants(SNIPPET, "s.c")
    code_start = SNIPPET.index("static uint8_t above")
    protected = [(m.start(), m.end()) for m in re.finditer(r'/\*.*?\*/|//[^\n]*|"[^"\n]*"', SNIPPET)]
    for m in ms:
        assert m.start >= code_start, f"mutated outside a function: {m}"
        assert not any(a <= m.start < b for a, b in protected), f"mutated a comment or string: {m}"
    # the tokenizer drops them too
    texts = [t.text for t in tokenize(SNIPPET)]
    assert "LIMIT" not in texts and "include" not in texts
    assert '"x < limit || x + 1"' in texts


def test_mutant_apply_and_diff():
    m = next(m for m in find_mutants(SNIPPET, "s.c") if m.operator == "ror-boundary" and m.original == ">=")
    out = m.apply(SNIPPET)
    assert "return (uint8_t)(x > limit);" in out and out.count("\n") == SNIPPET.count("\n")
    assert m.diff(SNIPPET) == ("return (uint8_t)(x >= limit);", "return (uint8_t)(x > limit);")
    with pytest.raises(ValueError, match="source changed"):
        m.apply(SNIPPET.replace(">=", "> "))


def test_every_core_file_is_parsed():
    """The configured sources (whatever their current content): mutants only in code."""
    cfg = load_config(ROOT / "tools" / "mutation.toml", ROOT)
    for path in cfg.files:
        src = path.read_text()
        ms = find_mutants(src, path.name)
        assert ms, path.name
        comments = [(c.start(), c.end()) for c in re.finditer(r"/\*.*?\*/|//[^\n]*", src, re.S)]
        assert not any(a <= m.start < b for m in ms for a, b in comments), path.name


def test_config_skips_missing_files_and_rejects_unknown_ones(tmp_path):
    core = tmp_path / "core"
    core.mkdir()
    (core / "a.c").write_text("int f(void);\n")
    (tmp_path / "t_a.py").write_text("")
    cfg_file = tmp_path / "m.toml"
    cfg_file.write_text('[mutation]\ncore = "core"\nfiles = ["a.c", "later.c"]\ntests = ["t_a.py", "t_b.py"]\n')
    cfg = load_config(cfg_file, tmp_path)
    assert cfg.files == ((core / "a.c").resolve(),) and cfg.skipped == ("later.c", "t_b.py")
    with pytest.raises(MutationError, match=r"source file nope\.c: no such file"):
        load_config(cfg_file, tmp_path, files=["nope.c"])


def test_sample_is_deterministic():
    planned = [Planned(f"x#{k}", Mutant("x", 1, 1, k, k + 1, "constant", "0", "1"), Path("x")) for k in range(50)]
    a, b = sample(planned, 7, seed=3), sample(planned, 7, seed=3)
    assert [p.mutant_id for p in a] == [p.mutant_id for p in b] and len(a) == 7
    assert sample(planned, None, 3) == planned


def test_first_failure_relative_to_root(tmp_path):
    out = "..F\n=== short test summary info ===\nFAILED ../tests/test_x.py::test_y[a b] - assert 1 == 2\n"
    run_dir = tmp_path / "m"
    run_dir.mkdir()
    assert first_failure(out, run_dir, tmp_path) == "tests/test_x.py::test_y[a b]"
    assert first_failure("ERROR tests/t.py - ImportError\n") == "tests/t.py"


TINY_C = """#include <stdint.h>
int32_t add(int32_t a, int32_t b);
int32_t count_to(int32_t n);
int32_t add(int32_t a, int32_t b)
{
    return a + b;
}
int32_t count_to(int32_t n)
{
    int32_t k = 0;
    while (k < n) {
        k++;
    }
    return k;
}
"""

TINY_TEST = """import ctypes, os
lib = ctypes.CDLL(os.environ["PYHIL_LIBVCU"])

def test_add():
    assert lib.add(2, 3) == 5

def test_count():
    assert lib.count_to(3) == 3
"""


@pytest.fixture
def tiny(tmp_path):
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        pytest.skip("no C compiler")
    src = tmp_path / "tiny.c"
    src.write_text(TINY_C)
    obj = tmp_path / "tiny.c.o"
    lib = tmp_path / "libtiny.so"
    step = CompileStep(str(tmp_path), (cc, "-O1", "-fPIC", "-Wall", "-Werror", "-o", str(obj), "-c", str(src)),
                       str(src), str(obj))
    recipe = Recipe((step,), str(tmp_path), (cc, "-shared", "-o", str(lib), str(obj)), str(lib))
    (tmp_path / "test_tiny.py").write_text(TINY_TEST)
    cfg = Config(tmp_path, tmp_path, (src,), (tmp_path / "test_tiny.py",), hypothesis_profile="default")
    return src, recipe, pytest_argv(cfg)


def run(tiny, tmp_path, pick, timeout_s: float = 20.0):
    src, recipe, argv = tiny
    text = src.read_text()
    m = next(m for m in find_mutants(text, "tiny.c") if pick(m))
    job = Job("tiny#1", m, str(src), m.apply(text), recipe, argv, timeout_s, str(tmp_path / "mut"), str(tmp_path))
    return run_mutant(job)


def test_a_known_mutant_is_killed_by_its_test(tiny, tmp_path):
    r = run(tiny, tmp_path, lambda m: m.operator == "arithmetic" and m.original == "+")
    assert r.status == "killed" and r.killed_by == "test_tiny.py::test_add", r
    assert not (tmp_path / "mut").exists(), "the mutant's directory is removed"


def test_survivor_and_hang(tiny, tmp_path):
    r = run(tiny, tmp_path, lambda m: m.operator == "ror-boundary" and m.original == "<")
    assert r.status == "killed" and r.killed_by == "test_tiny.py::test_count", r  # k <= n: 4
    # k = 1 instead of 0: count_to(3) is still 3, the only value the test tries
    r = run(tiny, tmp_path, lambda m: m.operator == "constant" and m.original == "0")
    assert r.status == "survived", r
    r = run(tiny, tmp_path, lambda m: m.operator == "stmt-delete" and m.original == "k++;", timeout_s=2.0)
    assert r.status == "timeout", r


def test_mutant_that_does_not_compile_is_invalid(tiny, tmp_path):
    src, recipe, argv = tiny
    text = src.read_text()
    start = text.index("a + b")
    m = Mutant("tiny.c", 6, 12, start, start + 5, "arithmetic", "a + b", "a + c")
    r = run_mutant(Job("tiny#2", m, str(src), m.apply(text), recipe, argv, 20.0, str(tmp_path / "bad"),
                       str(tmp_path)))
    assert r.status == "invalid" and re.match(r"tiny\.c:6:\d+: error: .c. undeclared", r.detail), r
