#!/usr/bin/env bash
# Builds the two libFuzzer targets with clang in build-fuzz/ and runs each for a bounded time.
# Usage: tests/service/fuzz/run_fuzz.sh [SECONDS_PER_TARGET]   (default 60)
# Exit status: 0 when neither target found a crash.
set -euo pipefail
cd "$(dirname "$0")/../../.."
seconds=${1:-60}
build=build-fuzz
CC=clang CXX=clang++ cmake -S . -B "$build" -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo \
  -DSTEREOFLOW_FUZZ=ON -DSTEREOFLOW_BUILD_TESTS=OFF -DSTEREOFLOW_BUILD_BENCH=OFF \
  -DCMAKE_CXX_FLAGS="-fsanitize=fuzzer-no-link,address,undefined -Wno-unused-command-line-argument" >/dev/null
cmake --build "$build" --target stereoflow-fuzz-control-request stereoflow-fuzz-config-loader -j2
corpus="$build/fuzz-corpus"
mkdir -p "$corpus/control" "$corpus/config"
cp config/stereoflowd.yaml "$corpus/config/shipped.yaml"
"$build/daemon/service/stereoflow-fuzz-control-request" -max_total_time="$seconds" -max_len=4096 \
  -rss_limit_mb=2048 "$corpus/control"
"$build/daemon/service/stereoflow-fuzz-config-loader" -max_total_time="$seconds" -max_len=8192 \
  -rss_limit_mb=2048 "$corpus/config"
echo "fuzz: no crash in ${seconds} s per target"
