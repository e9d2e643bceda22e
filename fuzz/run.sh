#!/usr/bin/env bash
# Runs every fuzz target for a bounded time and prints executions, executions/s and coverage.
#
#   fuzz/run.sh [SECONDS]     # default 60 s per target
#   fuzz/run.sh --build       # only build the targets (what a later run would build)
#
# Environment: JOBS (targets run at once, default 2), TARGETS (default: all seven),
# KEEP=<dir> (keep the inputs each run adds in <dir>/<target>; default: a scratch directory,
# so the committed corpus is only read). Needs nightly and cargo-fuzz
# (`rustup toolchain install nightly`, `cargo install cargo-fuzz --locked`).
# Exits non-zero if any target finds an input that breaks an invariant; the input is left in
# fuzz/artifacts/<target>/ (add it to fuzz/regressions/<target>/ with the fix).
set -euo pipefail
cd "$(dirname "$0")"
secs=${1:-60}
jobs=${JOBS:-2}
targets=${TARGETS:-"blob link mavlink head preprocess planner recovery memory"}
# Release code with debug assertions (overflow checks) on, no sanitizer: the core is safe Rust
# on the host (its only `unsafe`, the Arm DSP module, compiles for Arm alone), so ASan would
# only slow the search; integer overflow and out-of-bounds indexing panic either way.
# FEATURES (environment): cargo feature flags of the build, e.g. `--no-default-features
# --features libfuzzer` to leave the `mavlink` target (and its generated MAVLink code) out.
FLAGS="--release --debug-assertions --sanitizer none ${FEATURES:-}"
# `preprocess` and `planner` spend their time in per-pixel and per-MAC loops, where
# `-sanitizer-coverage-trace-compares` calls into libFuzzer on every compare (about two thirds
# of their time). They are built without it, in a target directory of their own, and reach
# more coverage in the same time (docs/FUZZING.md). The decoders of parsed structures (`blob`,
# `link`, `head`) keep it: their branches compare against header fields and bounds.
# LOOP_TARGETS (environment) overrides the list; `LOOP_TARGETS=" "` builds every target alike, in
# one target directory (CI's 20-second smoke runs, where one build is worth more than the speed).
LOOP_TARGETS=${LOOP_TARGETS-" preprocess planner "}
flags_of() {
  case "$LOOP_TARGETS" in
    *" $1 "*) echo "$FLAGS --no-trace-compares --target-dir target/no-trace-compares" ;;
    *) echo "$FLAGS" ;;
  esac
}
build_all() {
  local t
  for t in $targets; do
    cargo +nightly fuzz build $(flags_of "$t") "$t"
  done
}
if [ "${1:-}" = "--build" ]; then
  build_all
  exit 0
fi
scratch=$(mktemp -d)
trap 'rm -rf "$scratch"' EXIT

build_all

run_one() {
  local t=$1 new=${KEEP:+$KEEP/$1}
  new=${new:-$scratch/new-$t}
  mkdir -p "$new" "artifacts/$t" "regressions/$t"
  # The first corpus directory receives what the run adds; the committed ones are only read.
  cargo +nightly fuzz run $(flags_of "$t") "$t" "$new" "corpus/$t" "regressions/$t" -- \
    -max_total_time="$secs" -print_final_stats=1 -timeout=10 -rss_limit_mb=4096 \
    -artifact_prefix="artifacts/$t/" >"$scratch/$t.log" 2>&1
}

pids=() names=()
for t in $targets; do
  while [ "$(jobs -rp | wc -l)" -ge "$jobs" ]; do wait -n || true; done
  run_one "$t" & pids+=($!) names+=("$t")
done
failed=0
for i in "${!pids[@]}"; do
  if ! wait "${pids[$i]}"; then failed=1; echo "== ${names[$i]}: FAILED"; tail -40 "$scratch/${names[$i]}.log"; fi
done

printf '\n| target | seconds | executions | exec/s | coverage (edges) | corpus | result |\n|---|---:|---:|---:|---:|---:|---|\n'
for t in $targets; do
  log=$scratch/$t.log
  stat() { grep -o "stat::$1: *[0-9]*" "$log" | tail -1 | grep -o '[0-9]*$' || echo '?'; }
  cov=$(grep -o 'cov: [0-9]*' "$log" | tail -1 | grep -o '[0-9]*' || echo '?')
  corp=$(grep -o 'corp: [0-9]*' "$log" | tail -1 | grep -o '[0-9]*' || echo '?')
  res=ok; grep -q 'SUMMARY\|panicked\|deadly signal' "$log" && res=FINDING
  echo "| $t | $secs | $(stat number_of_executed_units) | $(stat average_exec_per_sec) | $cov | $corp | $res |"
done
exit $failed
