"""Mutation testing of the strategy and the safety code: `make mutation` (issue 8).

    pyhil mutation [--files F ...] [--tests T ...] [--max N] [--list] [--out DIR]

1. The unmutated core is built with CMake (firmware/CMakeLists.txt, target `vcu`, in
   build/mutation/baseline) with compile_commands.json, so every mutant is compiled with
   exactly the flags of the real build (-Werror included).
2. The relevant tests run once against it; they must pass. Their time sets the
   per-mutant timeout (a multiple of it: machine speed varies).
3. Every mutant (pyhil/cmutate.py) of the configured files (tools/mutation.toml) is a
   copy of one source with one change: only that file is recompiled, then linked with the
   baseline's other objects into its own libvcu.so. A mutant that does not compile is
   `invalid` (not scored). The tests run against it through PYHIL_LIBVCU with
   `-x -q -p no:cacheprovider --hypothesis-profile=dev --hypothesis-seed=0` from the
   mutant's own directory (a fresh Hypothesis database: results do not depend on the
   order of the sweep). A failure, an error or a crash kills the mutant; a run past the
   timeout is `timeout` (killed: an endless loop); a pass is `survived`.
4. The runs are tasks on Dask distributed: a LocalCluster with one single-threaded
   worker per core, or an existing cluster with --scheduler (its workers must see this
   checkout and the build directory at the same paths).

Score = (killed + timeout) / (killed + timeout + survived). mutation.json and
mutation.md (--out) list every mutant with its status and the test that killed it.
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import json
import logging
import os
import random
import re
import shlex
import shutil
import signal
import subprocess
import sys
import time
import tomllib
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

from pyhil.argtypes import output_dir
from pyhil.errors import UserError
from pyhil.parallel import ParallelError, run_jobs
from pyhil.resources import checkout
from pyhil.tools.cmutate import OPERATORS, CSyntaxError, Mutant, find_mutants

# Relative to the checkout (pyhil.resources.checkout).
DEFAULT_CONFIG = Path("tools") / "mutation.toml"
DEFAULT_WORK = Path("build") / "mutation"
DEFAULT_OUT = Path("results") / "mutation"
LIB_ENV = "PYHIL_LIBVCU"
log = logging.getLogger(__name__)
SCORED = ("killed", "timeout", "survived")


class MutationError(UserError):
    """The sweep cannot run (configuration, build or baseline problem)."""


# --------------------------------------------------------------------------- config

@dataclass(frozen=True)
class Config:
    root: Path
    core: Path
    files: tuple[Path, ...]
    tests: tuple[Path, ...]
    hypothesis_profile: str = "dev"
    hypothesis_seed: int = 0
    timeout_factor: float = 10.0
    timeout_slack_s: float = 10.0
    skipped: tuple[str, ...] = ()  # listed in the config but absent from the tree


def load_config(path: Path, root: Path | None = None, files: Sequence[str] | None = None,
                tests: Sequence[str] | None = None) -> Config:
    """The config file, with --files / --tests overriding its lists. Files named on the
    command line must exist; missing files of the config are skipped with a note.
    `root`: the checkout (default: pyhil.resources.checkout())."""
    root = root if root is not None else checkout()
    try:
        data = tomllib.loads(path.read_text())["mutation"]
    except FileNotFoundError as e:
        raise MutationError(f"{path}: mutation config not found") from e
    except (tomllib.TOMLDecodeError, KeyError) as e:
        raise MutationError(f"{path}: not a mutation config ([mutation] table): {e}") from e
    core = root / data.get("core", "firmware/vcu_c/core")
    skipped: list[str] = []

    def resolve(names: Sequence[str], base: Path, strict: bool, what: str) -> tuple[Path, ...]:
        out: list[Path] = []
        for name in names:
            candidates = [Path(name)] if Path(name).is_absolute() else [base / name, root / name, Path(name)]
            hit = next((c.resolve() for c in candidates if c.is_file()), None)
            if hit is None:
                if strict:
                    raise MutationError(f"{what} {name}: no such file (looked in {base} and {root})")
                skipped.append(name)
                continue
            if hit not in out:
                out.append(hit)
        if not out:
            raise MutationError(f"no {what} to use (listed: {', '.join(names) or 'none'})")
        return tuple(out)

    cfg_files = data.get("files", [])
    cfg_tests = data.get("tests", [])
    return Config(
        root=root,
        core=core,
        files=resolve(files if files else cfg_files, core, bool(files), "source file"),
        tests=resolve(tests if tests else cfg_tests, root, bool(tests), "test file"),
        hypothesis_profile=str(data.get("hypothesis_profile", "dev")),
        hypothesis_seed=int(data.get("hypothesis_seed", 0)),
        timeout_factor=float(data.get("timeout_factor", 10.0)),
        timeout_slack_s=float(data.get("timeout_slack_s", 10.0)),
        skipped=tuple(skipped),
    )


# --------------------------------------------------------------------------- building

@dataclass(frozen=True)
class CompileStep:
    cwd: str
    argv: tuple[str, ...]
    source: str  # absolute path, as in argv
    obj: str  # absolute path of the object file


@dataclass(frozen=True)
class Recipe:
    """How the shared library is built: rebuilt for a mutant with one source replaced."""

    steps: tuple[CompileStep, ...]
    link_cwd: str
    link_argv: tuple[str, ...]
    library: str  # absolute path of the baseline library

    def step_for(self, source: Path) -> CompileStep:
        for s in self.steps:
            if Path(s.source).resolve() == source.resolve():
                return s
        raise MutationError(f"{source}: not compiled into {Path(self.library).name} "
                            "(firmware/CMakeLists.txt VCU_CORE_SOURCES)")

    def build(self, source: Path, text: str, workdir: Path) -> tuple[Path | None, str]:
        """Compile `text` in place of `source` and link; (library or None, compiler log)."""
        step = self.step_for(source)
        workdir.mkdir(parents=True, exist_ok=True)
        mutated = workdir / source.name
        mutated.write_text(text)
        obj = workdir / (source.name + ".o")
        lib = workdir / Path(self.library).name
        if step.source not in step.argv:
            raise MutationError(f"{step.source}: not in its own compile command")
        argv = [str(mutated) if a == step.source else a for a in step.argv]
        argv[argv.index("-o") + 1] = str(obj)
        r = subprocess.run(argv, cwd=step.cwd, capture_output=True, text=True)
        if r.returncode != 0:
            return None, r.stdout + r.stderr
        link = list(self.link_argv)
        objs = {str(Path(self.link_cwd, a).resolve()): k for k, a in enumerate(link) if a.endswith(".o")}
        k = objs.get(str(Path(step.obj).resolve()))
        if k is None:
            raise MutationError(f"{step.obj}: not in the link command of {self.library}")
        link[k] = str(obj)
        link[link.index("-o") + 1] = str(lib)
        r = subprocess.run(link, cwd=self.link_cwd, capture_output=True, text=True)
        if r.returncode != 0:
            return None, r.stdout + r.stderr
        return lib, ""


def _output_of(argv: Sequence[str]) -> str:
    try:
        return argv[list(argv).index("-o") + 1]
    except (ValueError, IndexError) as e:
        raise MutationError(f"no -o in the command {' '.join(argv)[:200]}") from e


def cmake_recipe(firmware: Path, build_dir: Path, target: str = "vcu") -> Recipe:
    """Configure and build `target` with CMake (Makefiles generator, compile commands
    exported) and read back how it was compiled and linked."""
    if shutil.which("cmake") is None:
        raise MutationError("cmake not found: run tools/setup.sh (make build)")
    configure = ["cmake", "-S", str(firmware), "-B", str(build_dir), "-G", "Unix Makefiles",
                 "-DCMAKE_BUILD_TYPE=Release", "-DCMAKE_EXPORT_COMPILE_COMMANDS=ON",
                 f"-DPython3_EXECUTABLE={sys.executable}"]
    for argv in (configure, ["cmake", "--build", str(build_dir), "--target", target, "-j2"]):
        r = subprocess.run(argv, capture_output=True, text=True)
        if r.returncode != 0:
            raise MutationError(f"the unmutated build failed ({' '.join(argv[:4])} ...):\n"
                                f"{r.stdout[-3000:]}{r.stderr[-3000:]}")
    obj_dir = f"CMakeFiles/{target}.dir/"
    steps = []
    for e in json.loads((build_dir / "compile_commands.json").read_text()):
        argv = tuple(e["arguments"]) if "arguments" in e else tuple(shlex.split(e["command"]))
        out = _output_of(argv)
        if out.startswith(obj_dir) or f"/{obj_dir}" in out:
            steps.append(CompileStep(e["directory"], argv, str(Path(e["directory"], e["file"])),
                                     str(Path(e["directory"], out).resolve())))
    link_txt = build_dir / obj_dir / "link.txt"
    if not steps or not link_txt.is_file():
        raise MutationError(f"{build_dir}: no compile commands or link.txt for target {target}")
    link_argv = tuple(shlex.split(link_txt.read_text().strip()))
    library = str((build_dir / _output_of(link_argv)).resolve())
    return Recipe(tuple(steps), str(build_dir), link_argv, library)


# --------------------------------------------------------------------------- testing

@dataclass(frozen=True)
class TestRun:
    returncode: int | None  # None: stopped at the timeout
    output: str
    seconds: float


def pytest_argv(cfg: Config, python: str = sys.executable) -> tuple[str, ...]:
    return (python, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", "-p", "pyhil.tools.mutation_plugin",
            f"--hypothesis-profile={cfg.hypothesis_profile}", f"--hypothesis-seed={cfg.hypothesis_seed}",
            "--rootdir", str(cfg.root), *(str(t) for t in cfg.tests))


def run_tests(argv: Sequence[str], library: Path, cwd: Path, timeout_s: float | None) -> TestRun:
    """The tests against `library`, from `cwd`; killed (whole process group) at the timeout."""
    env = {**os.environ, LIB_ENV: str(library), "PYTHONDONTWRITEBYTECODE": "1"}
    t0 = time.monotonic()
    proc = subprocess.Popen(list(argv), cwd=cwd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, start_new_session=True)
    try:
        out, _ = proc.communicate(timeout=timeout_s)
        return TestRun(proc.returncode, out, time.monotonic() - t0)
    except subprocess.TimeoutExpired:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        out, _ = proc.communicate()
        return TestRun(None, out or "", time.monotonic() - t0)


_FAIL_RE = re.compile(r"^(FAILED|ERROR) (.+?)(?: - .*)?$", re.M)


def first_failure(output: str, cwd: Path | None = None, root: Path | None = None) -> str:
    """The first failed or erroring test of a pytest -q -ra output, its path relative to
    `root` (pytest prints it relative to the directory it ran in, `cwd`)."""
    m = _FAIL_RE.search(output)
    if m:
        node = m.group(2).strip()
        path, sep, rest = node.partition("::")
        if cwd is not None and root is not None and path.endswith(".py"):
            p = (cwd / path).resolve()
            if p.is_relative_to(root):
                path = p.relative_to(root).as_posix()
        return path + sep + rest
    lines = [ln for ln in output.splitlines() if ln.strip()]
    return lines[-1].strip()[:200] if lines else ""


# --------------------------------------------------------------------------- one mutant

@dataclass(frozen=True)
class Job:
    mutant_id: str
    mutant: Mutant
    source: str  # absolute path of the original file
    mutated_text: str
    recipe: Recipe
    test_argv: tuple[str, ...]
    timeout_s: float
    workdir: str
    root: str  # the killing test is reported relative to it
    keep: bool = False


@dataclass(frozen=True)
class Result:
    mutant_id: str
    status: str  # killed / survived / timeout / invalid / error
    killed_by: str = ""
    detail: str = ""
    seconds: float = 0.0


def run_mutant(job: Job) -> Result:
    """Build one mutant and run the tests on it (a Dask task; also callable directly)."""
    t0 = time.monotonic()
    workdir = Path(job.workdir)
    try:
        lib, log = job.recipe.build(Path(job.source), job.mutated_text, workdir)
        if lib is None:
            log = log.replace(str(workdir) + os.sep, "")
            err = next((ln for ln in log.splitlines() if "error" in ln), log.strip()[:200])
            return Result(job.mutant_id, "invalid", detail=err.strip()[:300], seconds=time.monotonic() - t0)
        run = run_tests(job.test_argv, lib, workdir, job.timeout_s)
        dt = time.monotonic() - t0
        if run.returncode is None:
            return Result(job.mutant_id, "timeout", detail=f"stopped after {job.timeout_s:.0f} s", seconds=dt)
        if run.returncode == 0:
            return Result(job.mutant_id, "survived", seconds=dt)
        failed = first_failure(run.output, workdir, Path(job.root))
        if run.returncode < 0:
            name = signal.Signals(-run.returncode).name
            return Result(job.mutant_id, "killed", f"crash ({name})", failed, dt)
        if run.returncode in (1, 2):
            return Result(job.mutant_id, "killed", failed, seconds=dt)
        return Result(job.mutant_id, "error", detail=f"pytest exit {run.returncode}: {run.output[-300:]}",
                      seconds=dt)
    finally:
        if not job.keep:
            shutil.rmtree(workdir, ignore_errors=True)


# --------------------------------------------------------------------------- the sweep

@dataclass(frozen=True)
class Planned:
    mutant_id: str
    mutant: Mutant
    source: Path


def plan(cfg: Config, operators: Sequence[str] = OPERATORS) -> tuple[list[Planned], dict[Path, str]]:
    """Every mutant of the configured files, with stable ids (file#n in source order)."""
    planned: list[Planned] = []
    texts: dict[Path, str] = {}
    for path in cfg.files:
        text = path.read_text()
        texts[path] = text
        name = path.relative_to(cfg.core).as_posix() if path.is_relative_to(cfg.core) else path.name
        try:
            mutants = find_mutants(text, name, tuple(operators))
        except CSyntaxError as e:
            raise MutationError(f"{path}: {e}") from e
        planned += [Planned(f"{name}#{k}", m, path) for k, m in enumerate(mutants, 1)]
    return planned, texts


def sample(planned: list[Planned], n: int | None, seed: int) -> list[Planned]:
    if n is None or n >= len(planned):
        return planned
    keep = set(random.Random(seed).sample(range(len(planned)), n))
    return [p for k, p in enumerate(planned) if k in keep]


def sweep(jobs: Sequence[Job], scheduler: str | None, workers: int,
          on_result: Callable[[Result], None]) -> list[Result]:
    """Run the jobs as Dask tasks (pyhil.parallel); results in completion order (partial
    on Ctrl-C)."""
    try:
        return run_jobs(run_mutant, jobs, workers, scheduler, on_result, name="mutant")
    except ParallelError as e:
        raise MutationError(str(e)) from e


@dataclass
class Summary:
    counts: dict[str, int] = field(default_factory=dict)

    @property
    def score(self) -> float | None:
        killed = self.counts.get("killed", 0) + self.counts.get("timeout", 0)
        scored = killed + self.counts.get("survived", 0)
        return killed / scored if scored else None


def summarize(results: Sequence[Result]) -> Summary:
    c = Counter(r.status for r in results)
    return Summary({s: c.get(s, 0) for s in ("killed", "timeout", "survived", "invalid", "error")})


def mutant_record(p: Planned, r: Result | None, text: str, root: Path) -> dict[str, object]:
    before, after = p.mutant.diff(text)
    m = p.mutant
    return {
        "id": p.mutant_id, "file": p.source.relative_to(root).as_posix() if p.source.is_relative_to(root)
        else str(p.source), "line": m.line, "col": m.col, "operator": m.operator,
        "original": m.original, "replacement": m.replacement, "before": before, "after": after,
        "status": r.status if r else "not run", "killed_by": r.killed_by if r else "",
        "detail": r.detail if r else "", "seconds": round(r.seconds, 2) if r else None,
    }


def _md_cell(s: object) -> str:
    return str(s).replace("|", "\\|").replace("\n", " ")


@dataclass(frozen=True)
class RunInfo:
    """The figures of a sweep (the head of mutation.json)."""

    score: float | None
    counts: dict[str, int]
    mutants_total: int
    mutants_run: int
    complete: bool
    files: list[str]
    tests: list[str]
    skipped: list[str]
    operators: list[str]
    baseline_s: float
    timeout_s: float
    wall_s: float
    workers: str
    command: str
    sources: dict[str, str]  # file -> sha256 prefix of the mutated source


def write_reports(out: Path, info: RunInfo, records: list[dict[str, object]]) -> None:
    out.mkdir(parents=True, exist_ok=True)
    (out / "mutation.json").write_text(json.dumps({**asdict(info), "mutants": records}, indent=1) + "\n")
    c = info.counts
    lines = [
        "# Mutation testing (make mutation)", "",
        f"Score: **{info.score * 100:.1f} %**" if info.score is not None else "Score: n/a",
        f"(killed {c['killed']} + timeout {c['timeout']} of {c['killed'] + c['timeout'] + c['survived']}"
        f" valid mutants; {c['invalid']} invalid, {c['error']} errors; {info.mutants_run} of"
        f" {info.mutants_total} mutants run).", "",
        f"- files: {', '.join(info.files)}",
        f"- tests: {', '.join(info.tests)}",
        f"- unmutated test run {info.baseline_s} s, timeout per mutant {info.timeout_s} s,"
        f" wall time {info.wall_s} s on {info.workers}",
        f"- command: `{info.command}`", "",
        "## Survivors", "",
    ]
    surv = [r for r in records if r["status"] == "survived"]
    if surv:
        lines += ["| id | file:line | operator | before | after |", "|---|---|---|---|---|"]
        lines += [f"| {r['id']} | {r['file']}:{r['line']} | {r['operator']} | `{_md_cell(r['before'])}` |"
                  f" `{_md_cell(r['after'])}` |" for r in surv]
    else:
        lines.append("None.")
    lines += ["", "## All mutants", "", "| id | file:line | operator | change | status | killed by / detail |",
              "|---|---|---|---|---|---|"]
    for r in records:
        change = f"`{_md_cell(r['original'])}` -> `{_md_cell(r['replacement'])}`"
        why = r["killed_by"] or r["detail"]
        lines.append(f"| {r['id']} | {r['file']}:{r['line']} | {r['operator']} | {change} | {r['status']} |"
                     f" {_md_cell(why)} |")
    (out / "mutation.md").write_text("\n".join(lines) + "\n")


def _rel(p: Path, root: Path) -> str:
    return p.relative_to(root).as_posix() if p.is_relative_to(root) else str(p)


def add_arguments(ap: argparse.ArgumentParser) -> None:
    """`pyhil mutation`'s options."""
    ap.add_argument("--config", type=Path, help="the mutation config (default: the checkout's tools/mutation.toml)")
    ap.add_argument("--files", nargs="+", help="core sources to mutate (names in the core dir or paths)")
    ap.add_argument("--tests", nargs="+", help="test files to run on each mutant")
    ap.add_argument("--operators", help=f"comma-separated subset of: {','.join(OPERATORS)}")
    ap.add_argument("--only", nargs="+", metavar="ID", help="run only these mutants (ids from --list)")
    ap.add_argument("--max", type=int, help="a deterministic sample of N mutants (seeded by --seed)")
    ap.add_argument("--seed", type=int, default=1, help="the sampling seed (default 1)")
    ap.add_argument("--list", action="store_true", help="print the mutants and exit")
    ap.add_argument("--out", type=output_dir, help="report dir (default: the checkout's results/mutation)")
    ap.add_argument("--work-dir", type=Path, help="builds (default: the checkout's build/mutation)")
    ap.add_argument("--scheduler", help="address of an existing Dask scheduler (default: a LocalCluster)")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1,
                    help="LocalCluster workers, one thread each (default: the number of cores)")
    ap.add_argument("--timeout-factor", type=float, help="timeout = factor x unmutated run + slack")
    ap.add_argument("--keep", action="store_true", help="keep each mutant's source, library and test dir")
    ap.add_argument("--fail-under", type=float, metavar="PCT", help="exit 1 if the score is below PCT")
    ap.add_argument("--quiet", "-q", action="store_true", help="print only survivors and the summary")


def run(args: argparse.Namespace) -> int:
    """`pyhil mutation`: the sweep; exit 0, 1 below --fail-under, 130 when cut short."""
    root = checkout()
    config = args.config or root / DEFAULT_CONFIG
    args.out = args.out or root / DEFAULT_OUT
    args.work_dir = args.work_dir or root / DEFAULT_WORK
    cfg = load_config(config, root, args.files, args.tests)
    if args.timeout_factor is not None:
        cfg = replace(cfg, timeout_factor=args.timeout_factor)
    for name in cfg.skipped:
        log.info("%s not in the tree, skipped", name)
    operators = tuple(args.operators.split(",")) if args.operators else OPERATORS
    bad = set(operators) - set(OPERATORS)
    if bad:
        raise MutationError(f"unknown operators {sorted(bad)}; known: {', '.join(OPERATORS)}")
    planned, texts = plan(cfg, operators)
    total = len(planned)
    if args.only:
        wanted = set(args.only)
        missing = wanted - {p.mutant_id for p in planned}
        if missing:
            raise MutationError(f"no such mutants: {', '.join(sorted(missing))} (see --list)")
        planned = [p for p in planned if p.mutant_id in wanted]
    planned = sample(planned, args.max, args.seed)
    if args.list:
        for p in planned:
            print(f"{p.mutant_id:18} {p.mutant.operator:12} {p.mutant.file}:{p.mutant.line:<4} "
                  f"{p.mutant.describe()}")
        by_op = Counter(p.mutant.operator for p in planned)
        print(f"{len(planned)} of {total} mutants: " + ", ".join(f"{k} {v}" for k, v in sorted(by_op.items())))
        return 0

    t_start = time.monotonic()
    work = args.work_dir.resolve()
    log.info("building the unmutated core (%s)", _rel(work / "baseline", root))
    recipe = cmake_recipe(cfg.root / "firmware", work / "baseline")
    for path in cfg.files:
        recipe.step_for(path)
    argv_tests = pytest_argv(cfg)
    base_dir = work / "mutants" / "baseline"
    shutil.rmtree(work / "mutants", ignore_errors=True)
    base_dir.mkdir(parents=True)
    log.info("the unmutated run: %s", " ".join(_rel(t, root) for t in cfg.tests))
    base = run_tests(argv_tests, Path(recipe.library), base_dir, None)
    if base.returncode != 0:
        raise MutationError(f"the tests fail on the unmutated core (exit {base.returncode}); fix that "
                            f"first:\n{base.output[-4000:]}")
    timeout_s = cfg.timeout_factor * base.seconds + cfg.timeout_slack_s
    log.info("unmutated run %.1f s -> timeout %.0f s per mutant; %d of %d mutants on %s", base.seconds, timeout_s,
             len(planned), total, args.scheduler or f"{args.workers} local Dask workers")
    jobs = [Job(p.mutant_id, p.mutant, str(p.source), p.mutant.apply(texts[p.source]), recipe, argv_tests,
                timeout_s, str(work / "mutants" / f"{k:05d}"), str(root), args.keep)
            for k, p in enumerate(planned)]
    by_id = {p.mutant_id: p for p in planned}
    done = 0

    def on_result(r: Result) -> None:
        nonlocal done
        done += 1
        p = by_id[r.mutant_id]
        if r.status == "survived" or not args.quiet:
            why = r.killed_by or r.detail
            print(f"[{done:4}/{len(jobs)}] {r.status:8} {r.mutant_id:18} {p.mutant.operator:12} "
                  f"{p.mutant.describe(40)}  {why[:80]}", flush=True)

    results = sweep(jobs, args.scheduler, args.workers, on_result)
    wall = time.monotonic() - t_start
    summary = summarize(results)
    res_by_id = {r.mutant_id: r for r in results}
    records = [mutant_record(p, res_by_id.get(p.mutant_id), texts[p.source], root) for p in planned]
    info = RunInfo(
        score=summary.score, counts=summary.counts, mutants_total=total, mutants_run=len(results),
        complete=len(results) == len(planned), files=[_rel(f, root) for f in cfg.files],
        tests=[_rel(t, root) for t in cfg.tests], skipped=list(cfg.skipped), operators=list(operators),
        baseline_s=round(base.seconds, 2), timeout_s=round(timeout_s, 1), wall_s=round(wall, 1),
        workers=args.scheduler or f"{args.workers} local Dask workers",
        command="pyhil " + " ".join(shlex.quote(a) for a in sys.argv[1:]),
        sources={_rel(f, root): _digest(texts[f]) for f in cfg.files},
    )
    write_reports(args.out, info, records)

    print()
    surv = [rec for rec in records if rec["status"] == "survived"]
    for rec in surv:
        print(f"SURVIVED {rec['id']} {rec['file']}:{rec['line']} {rec['operator']}")
        print(f"    - {rec['before']}\n    + {rec['after']}")
    for rec in (rec for rec in records if rec["status"] == "error"):
        print(f"ERROR    {rec['id']} {rec['file']}:{rec['line']}: {rec['detail']}")
    c = summary.counts
    valid = c["killed"] + c["timeout"] + c["survived"]
    score_txt = f"{summary.score * 100:.1f} %" if summary.score is not None else "n/a"
    print(f"\nmutation score {score_txt}: {c['killed']} killed + {c['timeout']} timeout of {valid} valid "
          f"mutants, {c['survived']} survived, {c['invalid']} invalid (do not compile), {c['error']} errors; "
          f"{len(results)} of {len(planned)} run ({total} in all); wall time {wall:.0f} s")
    print(f"reports: {_rel(args.out / 'mutation.md', root)}, {_rel(args.out / 'mutation.json', root)}")
    if len(results) != len(planned):
        return 130
    if args.fail_under is not None and (summary.score or 0.0) * 100 < args.fail_under:
        log.error("score below %s %%", args.fail_under)
        return 1
    return 0


def _digest(text: str) -> str:
    return hashlib.sha256(text.encode()).hexdigest()[:16]
