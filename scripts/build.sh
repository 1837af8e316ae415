#!/usr/bin/env bash
# Configures and builds stereoflow. Usage: scripts/build.sh [--sanitize|--tsan] [--debug]
# Build trees: build/ (Release), build-asan/ (ASan+UBSan), build-tsan/ (TSan).
set -euo pipefail
cd "$(dirname "$0")/.."

dir=build
type=Release
opts=()
for a in "$@"; do
  case "$a" in
    --sanitize) dir=build-asan; type=RelWithDebInfo; opts+=(-DSTEREOFLOW_SANITIZE=ON -DSTEREOFLOW_BUILD_BENCH=OFF) ;;
    --tsan) dir=build-tsan; type=RelWithDebInfo; opts+=(-DSTEREOFLOW_TSAN=ON -DSTEREOFLOW_BUILD_BENCH=OFF) ;;
    --debug) type=Debug ;;
    -h|--help) sed -n '2,3p' "$0"; exit 0 ;;
    *) echo "build.sh: unknown option $a" >&2; exit 2 ;;
  esac
done

# ccache with paths relative to the tree: a clone in another folder (CI) reuses the cache.
export CCACHE_BASEDIR="$PWD"
gen=()
if command -v ninja >/dev/null; then gen=(-G Ninja); fi
if [ ! -f "$dir/CMakeCache.txt" ]; then
  cmake -S . -B "$dir" "${gen[@]}" -DCMAKE_BUILD_TYPE="$type" "${opts[@]}"
fi
cmake --build "$dir" --parallel "$(nproc)"
echo "build: $dir ready"
