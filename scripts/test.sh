#!/usr/bin/env bash
# Installs what is missing, builds, and runs the test suite.
# Usage: scripts/test.sh [--extended] [--sanitize]
#   --extended  also the long runs: the 10-minute daemon soak (stereoflow-loadtest --minutes 10)
#               and bounded libFuzzer runs of the control-request handler and the config loader
#               (60 s each, clang); tests that look at STEREOFLOW_EXTENDED=1 run longer
#   --sanitize  also build under ASan+UBSan and run the suite there
set -euo pipefail
cd "$(dirname "$0")/.."

extended=0
sanitize=0
for a in "$@"; do
  case "$a" in
    --extended) extended=1 ;;
    --sanitize) sanitize=1 ;;
    -h|--help) sed -n '2,7p' "$0"; exit 0 ;;
    *) echo "test.sh: unknown option $a" >&2; exit 2 ;;
  esac
done

scripts/deps.sh
scripts/build.sh
export STEREOFLOW_EXTENDED=$extended
ctest --test-dir build --output-on-failure --timeout 900 -j "$(nproc)"
if [ "$extended" = 1 ]; then
  echo "== soak: 10 minutes of the synthetic scene at 60 FPS"
  build/daemon/service/stereoflow-loadtest --minutes 10
  echo "== fuzz: control requests and config loader"
  bash tests/service/fuzz/run_fuzz.sh 60
fi
if [ "$sanitize" = 1 ]; then
  scripts/build.sh --sanitize
  ASAN_OPTIONS=detect_leaks=1 UBSAN_OPTIONS=print_stacktrace=1 \
    ctest --test-dir build-asan --output-on-failure --timeout 1800 -j "$(nproc)"
fi
