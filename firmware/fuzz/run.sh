#!/usr/bin/env bash
# `make fuzz`: build the libFuzzer harnesses with clang, prove the checks can fail
# (fuzz_selftest), then run each harness for FUZZ_SECONDS (or FUZZ_RUNS executions)
# and print executions, rate and crashes/violations. Exit status 1 on any finding.
#
#   FUZZ_SECONDS=60   time per harness (default)
#   FUZZ_RUNS=N       a number of executions per harness instead of a time
#   FUZZ_GOAL=N       executions per harness to reach on these sources, counting the
#                     clean runs already in $FUZZ_OUT/ledger.tsv: a long run resumed
#                     adds up (a harness already there is skipped)
#   FUZZ_MAX_SECONDS  with FUZZ_RUNS: stop at this time even if the runs are not done
#   FUZZ_LEAN=1       the core without comparison tracing: about 1.8x the executions
#                     per second of fuzz_frames, for long runs (build.mk)
#   FUZZ_FORK=1       libFuzzer's fork mode with -ignore_crashes: a long run goes on
#                     past a finding and collects them all (still one process at a time)
#   FUZZ_WAIVE=R7,..  violations of these rules reported once instead of stopping
#                     (fuzz_safety also takes its check names: R7-chg, take-trq, ...)
#   FUZZ_ONLY=R8      fuzz_safety: every other check reported once instead of stopping
#   FUZZ_TARGETS="frames calib safety"   which harnesses
#   FUZZ_OUT=build/fuzz           binaries, corpora (kept between runs), artifacts, logs
#   CC=clang
# One process per harness (-jobs/-workers unset): the machine is shared.
set -euo pipefail
cd "$(dirname "$0")/../.."

FUZZ_SECONDS=${FUZZ_SECONDS:-60}
FUZZ_RUNS=${FUZZ_RUNS:-}
FUZZ_GOAL=${FUZZ_GOAL:-}
FUZZ_MAX_SECONDS=${FUZZ_MAX_SECONDS:-}
FUZZ_FORK=${FUZZ_FORK:-}
export FUZZ_WAIVE=${FUZZ_WAIVE:-}
export FUZZ_ONLY=${FUZZ_ONLY:-}
FUZZ_TARGETS=${FUZZ_TARGETS:-frames calib safety}
OUT=${FUZZ_OUT:-build/fuzz}
CC=${CC:-clang}
case "$CC" in *clang*) ;; *) CC=clang ;; esac # libFuzzer is clang's
command -v "$CC" >/dev/null || { echo "fuzz: $CC missing: apt-get install clang (tools/setup.sh)" >&2; exit 1; }

# Users type these on the command line: say what is wrong before building anything.
for v in FUZZ_SECONDS FUZZ_RUNS FUZZ_MAX_SECONDS FUZZ_GOAL; do
  case "${!v}" in '' | *[!0-9]*) [ -z "${!v}" ] || { echo "fuzz: $v=${!v}: a whole number is expected" >&2; exit 2; } ;; esac
  # 0 would mean "no limit" to libFuzzer: a run that never ends
  case "${!v}" in 0 | 0*) echo "fuzz: $v=${!v}: at least 1 (0 means no limit to libFuzzer)" >&2; exit 2 ;; esac
done
HARNESSES="frames calib safety"
for t in $FUZZ_TARGETS; do
  case " $HARNESSES " in *" $t "*) ;; *) echo "fuzz: FUZZ_TARGETS: no harness '$t' (there are: $HARNESSES)" >&2; exit 2 ;; esac
done

FUZZ=firmware/fuzz
mkdir -p "$OUT"
# build.mk: incremental, one compiler at a time (the machine is shared)
make --no-print-directory -s -f "$FUZZ/build.mk" OUT="$OUT" CC="$CC" FUZZ_LEAN="${FUZZ_LEAN:-}"

echo "fuzz: self-test (each rule check must catch a deliberate fault; the seeds must pass clean)"
"$OUT/fuzz_selftest" "$FUZZ"/seeds/frames/*
# fuzz_safety's oracle, check by check; the open findings are replayed for information
echo "fuzz: safety self-test (each check of the safety oracle must catch its fault; the seeds must pass clean)"
"$OUT/fuzz_safety_selftest" "$FUZZ"/seeds/safety/* --findings $(find "$FUZZ/findings" -type f -name 'safety_*' 2>/dev/null | sort)

# The ledger: one line per run that ended clean (finished or interrupted), with a hash
# of every source the harnesses are built from. Executions add up only on the same
# hash: any change to the core, the harnesses or their build starts the count again.
# The hash is of the code without its comments (gcc's preprocessor drops them and
# keeps the directives): ACSL contracts and comments do not change what is fuzzed.
LEDGER="$OUT/ledger.tsv"
FLAVOUR=full; [ -z "${FUZZ_LEAN:-}" ] || FLAVOUR=lean
code_of() { # a source without its comments (the file itself where gcc cannot)
  case "$1" in *.mk) cat "$1" ;; *) gcc -fpreprocessed -dD -E -P "$1" 2>/dev/null || cat "$1" ;; esac
}
SRC_HASH=$({ find firmware/vcu_c/core "$FUZZ" -type f \( -name '*.c' -o -name '*.h' -o -name '*.mk' \) -print \
  | LC_ALL=C sort | while read -r f; do printf '%s\n' "$f"; code_of "$f" | sha256sum; done
  "$CC" --version | head -1; } | sha256sum | cut -c1-16)
# firmware/fuzz/long-runs.tsv (committed, same format) keeps the clean long runs of
# earlier checkouts: a long run goes on from their count on the same sources.
RECORD="$FUZZ/long-runs.tsv"
ledger_execs() { # executions of harness $1 on these sources, in the ledger and the record
  local files=()
  for f in "$LEDGER" "$RECORD"; do [ ! -f "$f" ] || files+=("$f"); done
  [ "${#files[@]}" -gt 0 ] || { echo 0; return; }
  # a line copied into the record and still in the ledger counts once
  awk -F'\t' -v h="$1" -v s="$SRC_HASH" '$2 == h && $3 == s && !seen[$0]++ { n += $5 } END { print n + 0 }' "${files[@]}"
}
ledger_add() { # harness, executions, how it ended
  printf '%s\t%s\t%s\t%s\t%s\t%s\n' "$(date -u +%FT%TZ)" "$1" "$SRC_HASH" "$FLAVOUR" \
    "$2" "$3" >>"$LEDGER"
  echo "fuzz: $1: $(ledger_execs "$1") executions clean on these sources (hash $SRC_HASH) in all runs of $LEDGER and $RECORD"
}

export ASAN_OPTIONS=${ASAN_OPTIONS:-abort_on_error=1:detect_leaks=1:symbolize=1}
export UBSAN_OPTIONS=${UBSAN_OPTIONS:-print_stacktrace=1:halt_on_error=1}
status=0
for t in $FUZZ_TARGETS; do
  corpus="$OUT/corpus/$t" artifacts="$OUT/artifacts/$t/" log="$OUT/$t.log"
  mkdir -p "$corpus" "$artifacts"
  case $t in frames) max_len=2048 ;; *) max_len=1024 ;; esac # safety: 44 steps of 23 bytes
  runs=$FUZZ_RUNS
  if [ -n "$FUZZ_GOAL" ] && [ -n "$FUZZ_RUNS" ]; then
    echo "fuzz: FUZZ_GOAL and FUZZ_RUNS both set: give one (the goal counts the ledger's runs, FUZZ_RUNS does not)" >&2
    exit 2
  fi
  if [ -n "$FUZZ_GOAL" ]; then
    done_execs=$(ledger_execs "$t")
    if [ "$done_execs" -ge "$FUZZ_GOAL" ]; then
      echo "fuzz: $t: $done_execs executions already clean on these sources (hash $SRC_HASH): goal $FUZZ_GOAL reached"
      continue
    fi
    runs=$((FUZZ_GOAL - done_execs))
    echo "fuzz: $t: $done_execs of $FUZZ_GOAL executions done on these sources (hash $SRC_HASH); $runs to go"
  fi
  if [ -n "$runs" ]; then
    limit=(-runs="$runs"); what="$runs runs"
    [ -z "$FUZZ_MAX_SECONDS" ] || { limit+=(-max_total_time="$FUZZ_MAX_SECONDS"); what+=" (at most $FUZZ_MAX_SECONDS s)"; }
  else
    limit=(-max_total_time="$FUZZ_SECONDS"); what="${FUZZ_SECONDS} s"
  fi
  [ -z "$FUZZ_FORK" ] || { limit+=(-fork=1 -ignore_crashes=1); what+=", fork mode"; }
  # Findings are crash-, leak-, timeout- and oom- files; libFuzzer's slow-unit- files
  # (an input over 10 s, which a starved machine makes of any) are only reported.
  findings() { find "$artifacts" -type f ! -name 'slow-unit-*' | wc -l; }
  before=$(findings)
  slow_before=$(find "$artifacts" -type f -name 'slow-unit-*' | wc -l)
  touch "$log.start"
  [ -z "${FUZZ_LEAN:-}" ] || what+=", lean build (no comparison tracing)"
  echo "fuzz: $t for $what (corpus $corpus, log $log)${FUZZ_WAIVE:+, waived: $FUZZ_WAIVE}${FUZZ_ONLY:+, only: $FUZZ_ONLY}"
  t0=$(date +%s)
  set +e
  "$OUT/fuzz_$t" "${limit[@]}" -max_len="$max_len" -timeout=10 -rss_limit_mb=2048 -print_final_stats=1 \
    -artifact_prefix="$artifacts" "$corpus" "$FUZZ/seeds/$t" >"$log" 2>&1
  rc=$?
  set -e
  secs=$(( $(date +%s) - t0 ))
  if [ -z "$FUZZ_FORK" ]; then
    execs=$(sed -n 's/^stat::number_of_executed_units: *//p' "$log" | tail -1)
    cov="$({ grep -o 'cov: [0-9]*' "$log" || true; } | tail -1 | cut -d' ' -f2) edges,"
  else # fork mode: "#N: cov: C ft: F corp: ... oom/timeout/crash: a/b/c ..."
    execs=$(sed -n 's/^#\([0-9]*\): cov:.*/\1/p' "$log" | tail -1)
    cov="$(sed -n 's/^#[0-9]*: cov: \([0-9]*\).*/\1/p' "$log" | tail -1) coverage features,"
  fi
  rate=$(( ${execs:-0} / (secs > 0 ? secs : 1) ))
  found=$(( $(findings) - before ))
  slow=$(( $(find "$artifacts" -type f -name 'slow-unit-*' | wc -l) - slow_before ))
  inputs=$(find "$corpus" -type f | wc -l)
  # (fork mode keeps the children's messages to itself: no count there)
  waived=""
  if [ -n "$FUZZ_WAIVE$FUZZ_ONLY" ] && [ -z "$FUZZ_FORK" ]; then
    ! grep -q 'waived (FUZZ_' "$log" || waived=" (met a waived finding: ${FUZZ_WAIVE}${FUZZ_ONLY:+ (only $FUZZ_ONLY)})"
  fi
  if [ "$rc" -eq 72 ] && [ "$found" -eq 0 ] && grep -q 'libFuzzer: run interrupted' "$log"; then
    # libFuzzer's exit code for SIGINT/SIGTERM: stopped, not a finding
    echo "fuzz: $t: interrupted after ${execs:-?} executions in $secs s, 0 crashes, 0 violations so far (corpus $inputs inputs kept)"
    [ -n "$FUZZ_FORK" ] || ledger_add "$t" "${execs:-0}" interrupted
    exit 130
  elif [ "$rc" -ne 0 ] || [ "$found" -ne 0 ]; then
    status=1
    echo "fuzz: $t: ${execs:-?} executions, FAILED (exit $rc, $found new artifact(s) in $artifacts)"
    grep -m3 -E 'VIOLATION|ERROR: AddressSanitizer|runtime error|ERROR: libFuzzer|SUMMARY' "$log" | sed 's/^/  /' || true
    # The fuzzing build traps on UB without a message: the replay build names it.
    for a in $(find "$artifacts" -type f ! -name 'slow-unit-*' -newer "$log.start" | head -5); do
      echo "  reproducer: $a"
      echo "  replay: $OUT/fuzz_${t}_replay $a"
      ("$OUT/fuzz_${t}_replay" "$a" 2>&1; true) 2>/dev/null | grep -m3 -E 'VIOLATION|runtime error|ERROR: AddressSanitizer' | sed 's/^/    /' || true
    done
  else
    echo "fuzz: $t: ${execs:-?} executions in $secs s ($rate/s), 0 crashes, 0 violations, $cov corpus $inputs inputs$waived"
    # A slow unit is a finding when it is slow by itself: each is replayed, and one
    # that takes over a second alone (10 ms tasks: it would be a worst case) fails.
    slow_alone=0
    for a in $(find "$artifacts" -type f -name 'slow-unit-*' -newer "$log.start"); do
      r0=$(date +%s%N)
      timeout 10 "$OUT/fuzz_${t}_replay" "$a" >/dev/null 2>&1 || true
      ms=$(( ($(date +%s%N) - r0) / 1000000 ))
      if [ "$ms" -gt 1000 ]; then
        slow_alone=$((slow_alone + 1)); echo "  slow by itself: $a (replay $ms ms)"
      else
        echo "  slow only on a starved machine: $a (replay $ms ms)"
      fi
    done
    if [ "$slow_alone" -gt 0 ]; then
      status=1
      echo "fuzz: $t: FAILED: $slow_alone input(s) slow by themselves (over 1 s to replay), in $artifacts"
    else
      [ "$slow" -eq 0 ] || echo "fuzz: $t: $slow input(s) over 10 s while fuzzing, each under 1 s alone: a starved machine, not findings"
      [ -n "$FUZZ_FORK$waived" ] || ledger_add "$t" "${execs:-0}" finished
    fi
  fi
done
exit $status
