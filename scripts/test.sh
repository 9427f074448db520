#!/usr/bin/env bash
# The test suite, as CI runs it (.ci/run: scripts/install-deps.sh && scripts/test.sh).
#
#   scripts/test.sh          all three stages (about 40 min on a quiet 2-core machine)
#   scripts/test.sh --fast   stage 1 only: the Release build and the whole suite
#
# 1. Release (build/): build everything, run the whole suite.
# 2. ASan + UBSan (build-asan/): the whole suite again but two matplotlib-bound tests, the
#    slowest at smaller sizes (tests/test_sizes.h); any report fails its test.
# 3. TSan (build-tsan/): only the programs whose tests run threads, and only those tests.
#    Debian's libtbb is not instrumented; tests/tsan.supp says what is suppressed and why.
#
# Sanitizer builds are RelWithDebInfo with line tables only (-g1), so reports carry file:line,
# and skip the benchmarks.
# The first failing stage stops the script with a non-zero status.
set -euo pipefail
cd "$(dirname "$0")/.."

fast=0
for arg in "$@"; do
  case "$arg" in
    --fast) fast=1 ;;
    -h | --help) sed -n '2,15p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
    *) echo "scripts/test.sh: unknown option '$arg' (try --help)" >&2; exit 2 ;;
  esac
done

script_start=$SECONDS
stage_start=$SECONDS
stage_name=""
summary=()
elapsed() { local s=$(($2 - $1)); printf '%dm%02ds' $((s / 60)) $((s % 60)); }
stage() {  # stage NAME: closes the previous stage, prints a header
  if [ -n "$stage_name" ]; then summary+=("$(elapsed "$stage_start" "$SECONDS")  $stage_name"); fi
  stage_name="$1"
  stage_start=$SECONDS
  printf '\n==== [%s, +%s] %s\n' "$(date +%H:%M:%S)" "$(elapsed "$script_start" "$SECONDS")" "$1"
}
finish() {
  local rc=$?
  local status=""
  if [ "$rc" -ne 0 ]; then status="  (FAILED)"; fi
  if [ -n "$stage_name" ]; then summary+=("$(elapsed "$stage_start" "$SECONDS")  $stage_name$status"); fi
  printf '\n==== summary\n'
  printf '  %s\n' "${summary[@]}"
  printf '  %s  total, exit status %d\n' "$(elapsed "$script_start" "$SECONDS")" "$rc"
}
trap finish EXIT

# ---------------------------------------------------------------- 1. Release
stage "release: configure + build (build/)"
cmake -S . -B build -DCMAKE_BUILD_TYPE=Release -DENDOCP_SANITIZE=
cmake --build build -j2
stage "release: ctest"
ctest --test-dir build --output-on-failure -j2

if [ "$fast" -eq 1 ]; then exit 0; fi

# ---------------------------------------------------------------- 2. ASan + UBSan
# ENDOCP_SANITIZE=address compiles with -fsanitize=address,undefined
# -fno-sanitize-recover=undefined (CMakeLists.txt). The options below turn every report
# (ASan, LeakSanitizer, UBSan) into an abort, which ctest reports as a failed test; the
# endocp processes that tests/cli starts inherit them. tests/lsan.supp names the one leak
# that is not ours (HDF5's, on a damaged object header) and why it can only name the library.
# Left out of this stage: the two tests whose time goes to matplotlib drawing every figure
# of a run (Python, not instrumented); the C++ they reach is what Plot.* and Cli.* run here.
asan_skip='^(Plot\.ARunFileGetsEveryFigurePerMethod|Python\.ReportGammaStudyAndCaseFigures)$'
stage "asan+ubsan: configure + build (build-asan/)"
cmake -S . -B build-asan -DCMAKE_BUILD_TYPE=RelWithDebInfo -DENDOCP_SANITIZE=address \
  -DENDOCP_BUILD_BENCH=OFF
cmake --build build-asan -j2
stage "asan+ubsan: ctest"
LSAN_OPTIONS="suppressions=$PWD/tests/lsan.supp:print_suppressions=0" \
ASAN_OPTIONS="halt_on_error=1:abort_on_error=1:detect_leaks=1:check_initialization_order=1:strict_init_order=1:detect_stack_use_after_return=1" \
UBSAN_OPTIONS="halt_on_error=1:abort_on_error=1:print_stacktrace=1" \
  ctest --test-dir build-asan --output-on-failure -j2 -E "$asan_skip"

# ---------------------------------------------------------------- 3. TSan
# The test programs that start threads (TBB pipelines and parallel_for, std::thread) and,
# in them, the tests that use more than one thread or go through the TBB batch runner.
tsan_targets=()
for t in test_batch test_fault_injection test_protocol test_training_data test_lstm_training test_shard_merge \
         test_native_solver test_ipopt_solver; do
  if compgen -G "tests/*/$t.cpp" > /dev/null; then tsan_targets+=("$t"); fi
done
tsan_tests='^(Batch\.|ShardMerge\.|FaultInjection\.|Protocol\.|TrainingData\.TrainingFromTheFile|LstmTraining\.|NativeSolver\.TwoThreads|Threads/IpoptSolverThreads\.)'
stage "tsan: configure + build ${tsan_targets[*]} (build-tsan/)"
cmake -S . -B build-tsan -DCMAKE_BUILD_TYPE=RelWithDebInfo -DENDOCP_SANITIZE=thread \
  -DENDOCP_BUILD_BENCH=OFF
cmake --build build-tsan -j2 --target "${tsan_targets[@]}"
stage "tsan: ctest -R '$tsan_tests'"
# history_size=7: the largest per-thread history, so TSan can restore the stack of the
# earlier access of a report; the suppressions may need it to recognise a TBB frame.
TSAN_OPTIONS="suppressions=$PWD/tests/tsan.supp halt_on_error=1 second_deadlock_stack=1 history_size=7" \
  ctest --test-dir build-tsan --output-on-failure -j2 -R "$tsan_tests" --no-tests=error
