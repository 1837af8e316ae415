#!/usr/bin/env bash
# Installs what is missing, builds, and runs the test suite; then builds the core library, its
# tests and the benchmark as an x86-64-v3 packager build without SIMD clones (build-v3/,
# scripts/build.sh --v3) and runs the core tests there (skipped on a CPU without AVX2).
# Usage: scripts/test.sh [--extended] [--sanitize] [--tsan]
#   --extended  also the long runs: the 10-minute daemon soak (stereoflow-loadtest --minutes 10)
#               and bounded libFuzzer runs of the control-request handler and the config loader
#               (60 s each, build-fuzz/: clang, tests/service/fuzz/run_fuzz.sh); tests that look at
#               STEREOFLOW_EXTENDED=1 run longer or only then (the 10-minute chaos soak,
#               tests/faults/chaos_soak_test.cpp)
#   --sanitize  also build the daemon, client and capture suites under ASan+UBSan (build-asan/,
#               the default compiler, no fuzz instrumentation) and run them there
#   --tsan      also build the same suites under ThreadSanitizer (build-tsan/) and run them there
#               (OpenCV serial, tests/tsan/tsan.supp for uninstrumented libraries)
set -euo pipefail
cd "$(dirname "$0")/.."

extended=0
sanitize=0
tsan=0
for a in "$@"; do
  case "$a" in
    --extended) extended=1 ;;
    --sanitize) sanitize=1 ;;
    --tsan) tsan=1 ;;
    -h|--help) sed -n '2,14p' "$0"; exit 0 ;;
    *) echo "test.sh: unknown option $a" >&2; exit 2 ;;
  esac
done

scripts/deps.sh
scripts/build.sh
scripts/node_deps.sh build
export STEREOFLOW_EXTENDED=$extended
ctest --test-dir build --output-on-failure --timeout 900 -j "$(nproc)"
if grep -qw avx2 /proc/cpuinfo && grep -qw fma /proc/cpuinfo && grep -qw bmi2 /proc/cpuinfo; then
  echo "== x86-64-v3 without SIMD clones: the core library, its tests and the benchmark"
  v3_targets=(stereoflow-bench)
  for f in tests/core/*_test.cpp; do v3_targets+=("core_$(basename "$f" .cpp)"); done
  scripts/build.sh --v3 "${v3_targets[@]}"
  ctest --test-dir build-v3 --output-on-failure --timeout 900 -j "$(nproc)" -L '^core$'
else
  echo "== x86-64-v3 pass skipped: this CPU has no AVX2/FMA/BMI2"
fi
if [ "$extended" = 1 ]; then
  echo "== soak: 10 minutes of the synthetic scene at 60 FPS"
  build/daemon/service/stereoflow-loadtest --minutes 10
  echo "== fuzz: control requests and config loader"
  bash tests/service/fuzz/run_fuzz.sh 60
fi

# The sanitizer passes cover the threaded, process-level code: the daemon (tests/service), the
# client library and CLI (tests/client) and capture (tests/capture). Only those test programs
# (and the executables they start) are built. The install test is left out: it builds a
# separate, uninstrumented project against the instrumented library.
sanitized_suite() {
  local flag=$1 dir=$2
  local targets=()
  for f in tests/service/*_test.cpp tests/client/*_test.cpp tests/capture/*_test.cpp; do
    local folder name
    folder=$(basename "$(dirname "$f")")
    name=$(basename "$f" .cpp)
    [ "$name" = install_test ] && continue
    targets+=("${folder}_${name}")
  done
  scripts/build.sh "$flag" "${targets[@]}"
  ctest --test-dir "$dir" --output-on-failure --timeout 1800 -L '^(service|client|capture)$' \
    -E 'ClientInstall|_NOT_BUILT'
}
# Any report fails the test that saw it (the daemon's exit status, or the test process).
# STEREOFLOW_TEST_WAIT_SCALE lengthens how long the daemon harnesses wait (tests/wait_scale.hpp):
# the instrumented daemon starts and runs several times slower. No assertion changes with it.
if [ "$sanitize" = 1 ]; then
  (export ASAN_OPTIONS=detect_leaks=1 UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1 \
     STEREOFLOW_TEST_WAIT_SCALE=${STEREOFLOW_TEST_WAIT_SCALE:-4}
   sanitized_suite --sanitize build-asan)
fi
if [ "$tsan" = 1 ]; then
  # The suppressions name uninstrumented system libraries only, each with its reason.
  # The TSan flow stage costs ~400 ms CPU a frame (every byte access is instrumented): the test
  # daemons play the scene 60 times slower (1 frame/s, every frame processed, cameras in step).
  (export TSAN_OPTIONS="halt_on_error=1 second_deadlock_stack=1 suppressions=$PWD/tests/tsan/tsan.supp" \
     STEREOFLOW_TEST_WAIT_SCALE=${STEREOFLOW_TEST_WAIT_SCALE:-10} \
     STEREOFLOW_TEST_SLOW_MOTION=${STEREOFLOW_TEST_SLOW_MOTION:-60}
   sanitized_suite --tsan build-tsan)
fi
