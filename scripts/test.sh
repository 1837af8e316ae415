#!/usr/bin/env bash
# Installs what is missing, builds, and runs the test suite.
# Usage: scripts/test.sh [--extended] [--sanitize]
#   --extended  also the long soaks and bounded fuzz runs (STEREOFLOW_EXTENDED=1)
#   --sanitize  also build under ASan+UBSan and run the suite there
set -euo pipefail
cd "$(dirname "$0")/.."

extended=0
sanitize=0
for a in "$@"; do
  case "$a" in
    --extended) extended=1 ;;
    --sanitize) sanitize=1 ;;
    -h|--help) sed -n '2,5p' "$0"; exit 0 ;;
    *) echo "test.sh: unknown option $a" >&2; exit 2 ;;
  esac
done

scripts/deps.sh
scripts/build.sh
export STEREOFLOW_EXTENDED=$extended
ctest --test-dir build --output-on-failure --timeout 900 -j "$(nproc)"
if [ "$sanitize" = 1 ]; then
  scripts/build.sh --sanitize
  ASAN_OPTIONS=detect_leaks=1 UBSAN_OPTIONS=print_stacktrace=1 \
    ctest --test-dir build-asan --output-on-failure --timeout 1800 -j "$(nproc)"
fi
