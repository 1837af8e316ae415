#!/usr/bin/env bash
# Configures and builds stereoflow. Usage: scripts/build.sh [--sanitize|--tsan|--fuzz|--v3] [--debug] [TARGET...]
# Build trees: build/ (Release), build-asan/ (ASan+UBSan), build-tsan/ (TSan), build-fuzz/
# (clang, ASan+UBSan + libFuzzer coverage, for tests/service/fuzz), build-v3/ (Release with
# -march=x86-64-v3 -DSTEREOFLOW_NO_CLONES, as a packager's or -march=native build on an AVX2
# machine: no SIMD clones, warnings not errors). Warnings are errors (STEREOFLOW_WERROR) in
# every tree but build-v3/. TARGETs: build only those (e.g. service_daemon_integration_test);
# default everything.
set -euo pipefail
cd "$(dirname "$0")/.."

dir=build
type=Release
werror=ON
opts=()
targets=()
for a in "$@"; do
  case "$a" in
    # Plain ASan+UBSan with the default compiler: no libFuzzer coverage instrumentation, which
    # slowed the daemon below the rate the integration tests need (build-fuzz/ has it).
    --sanitize) dir=build-asan; type=RelWithDebInfo; opts+=(-DSTEREOFLOW_SANITIZE=ON -DSTEREOFLOW_BUILD_BENCH=OFF) ;;
    --fuzz) dir=build-fuzz; type=RelWithDebInfo
      opts+=(-DSTEREOFLOW_SANITIZE=ON -DSTEREOFLOW_FUZZ=ON -DSTEREOFLOW_BUILD_BENCH=OFF -DSTEREOFLOW_BUILD_TESTS=OFF)
      if ! command -v clang++ >/dev/null; then
        echo "build.sh: --fuzz needs clang (libFuzzer); scripts/deps.sh installs it" >&2
        exit 2
      fi
      export CC=clang CXX=clang++ ;;
    --tsan) dir=build-tsan; type=RelWithDebInfo; opts+=(-DSTEREOFLOW_TSAN=ON -DSTEREOFLOW_BUILD_BENCH=OFF) ;;
    --v3) dir=build-v3; werror=OFF
      opts+=("-DCMAKE_CXX_FLAGS=-march=x86-64-v3 -DSTEREOFLOW_NO_CLONES") ;;
    --debug) type=Debug ;;
    -h|--help) sed -n '2,8p' "$0"; exit 0 ;;
    -*) echo "build.sh: unknown option $a" >&2; exit 2 ;;
    *) targets+=(--target "$a") ;;
  esac
done

# ccache with paths relative to the tree: a clone in another folder (CI) reuses the cache.
export CCACHE_BASEDIR="$PWD"
gen=()
if command -v ninja >/dev/null; then gen=(-G Ninja); fi
# An older build-asan/ configured as the clang tree with the fuzz instrumentation is
# not reused (its compiler cannot be changed in place).
if [ "$dir" = build-asan ] && [ -f "$dir/CMakeCache.txt" ] && grep -q '^STEREOFLOW_FUZZ:BOOL=ON' "$dir/CMakeCache.txt"; then
  echo "build.sh: $dir was configured with the fuzz instrumentation (now in build-fuzz/); remove $dir and retry" >&2
  exit 2
fi
if [ ! -f "$dir/CMakeCache.txt" ]; then
  cmake -S . -B "$dir" "${gen[@]}" -DCMAKE_BUILD_TYPE="$type" -DSTEREOFLOW_WERROR="$werror" "${opts[@]}"
elif ! grep -q "^STEREOFLOW_WERROR:BOOL=$werror\$" "$dir/CMakeCache.txt"; then
  # A tree configured before the option existed (or by hand) gets this script's setting.
  cmake -S . -B "$dir" -DSTEREOFLOW_WERROR="$werror"
fi
cmake --build "$dir" --parallel "$(nproc)" "${targets[@]}"
echo "build: $dir ready"
