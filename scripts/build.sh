#!/usr/bin/env bash
# Configures and builds stereoflow. Usage: scripts/build.sh [--sanitize|--tsan] [--debug] [TARGET...]
# Build trees: build/ (Release), build-asan/ (ASan+UBSan), build-tsan/ (TSan). TARGETs: build
# only those (e.g. service_daemon_integration_test); default everything.
set -euo pipefail
cd "$(dirname "$0")/.."

dir=build
type=Release
opts=()
targets=()
for a in "$@"; do
  case "$a" in
    --sanitize) dir=build-asan; type=RelWithDebInfo; opts+=(-DSTEREOFLOW_SANITIZE=ON -DSTEREOFLOW_BUILD_BENCH=OFF)
      # With clang the same tree also builds the libFuzzer targets (tests/service/fuzz).
      if command -v clang++ >/dev/null; then
        export CC=clang CXX=clang++
        opts+=(-DSTEREOFLOW_FUZZ=ON)
      fi ;;
    --tsan) dir=build-tsan; type=RelWithDebInfo; opts+=(-DSTEREOFLOW_TSAN=ON -DSTEREOFLOW_BUILD_BENCH=OFF) ;;
    --debug) type=Debug ;;
    -h|--help) sed -n '2,4p' "$0"; exit 0 ;;
    -*) echo "build.sh: unknown option $a" >&2; exit 2 ;;
    *) targets+=(--target "$a") ;;
  esac
done

# ccache with paths relative to the tree: a clone in another folder (CI) reuses the cache.
export CCACHE_BASEDIR="$PWD"
gen=()
if command -v ninja >/dev/null; then gen=(-G Ninja); fi
if [ ! -f "$dir/CMakeCache.txt" ]; then
  cmake -S . -B "$dir" "${gen[@]}" -DCMAKE_BUILD_TYPE="$type" "${opts[@]}"
fi
cmake --build "$dir" --parallel "$(nproc)" "${targets[@]}"
echo "build: $dir ready"
