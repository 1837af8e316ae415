#!/usr/bin/env bash
# Builds the two libFuzzer targets in the fuzz tree (build-fuzz/: clang, ASan+UBSan and libFuzzer's
# coverage instrumentation, configured by scripts/build.sh --fuzz) and runs each for a bounded
# time, starting from the seed corpus in tests/service/fuzz/corpus/ (copied, so the tree's seeds
# stay small).
# Usage: tests/service/fuzz/run_fuzz.sh [SECONDS_PER_TARGET]   (default 60)
# Exit status: 0 when neither target found a crash, leak or undefined behaviour; otherwise the
# reproducer is left in build-fuzz/fuzz-artifacts/ (replay it: TARGET FILE).
set -euo pipefail
cd "$(dirname "$0")/../../.."
seconds=${1:-60}
build=build-fuzz
scripts/build.sh --fuzz stereoflow-fuzz-control-request stereoflow-fuzz-config-loader
work="$build/fuzz-corpus"
artifacts="$build/fuzz-artifacts"
mkdir -p "$work/control" "$work/config" "$artifacts"
cp tests/service/fuzz/corpus/control/* "$work/control/"
cp tests/service/fuzz/corpus/config/* "$work/config/"
cp config/stereoflowd.yaml "$work/config/shipped.yaml"
export ASAN_OPTIONS=detect_leaks=1 UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1
for target in control-request:control:4096 config-loader:config:8192; do
  IFS=: read -r name dir max_len <<<"$target"
  echo "== fuzz $name for ${seconds} s"
  "$build/daemon/service/stereoflow-fuzz-$name" -max_total_time="$seconds" -max_len="$max_len" \
    -rss_limit_mb=2048 -print_final_stats=1 -artifact_prefix="$artifacts/$name-" "$work/$dir"
done
echo "fuzz: no crash in ${seconds} s per target"
