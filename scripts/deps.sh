#!/usr/bin/env bash
# Installs the Debian packages stereoflow needs, only those that are missing. Idempotent.
# Usage: scripts/deps.sh            (build + run + test dependencies)
set -euo pipefail

PACKAGES=(
  # toolchain
  build-essential cmake ninja-build pkg-config git ccache clang-format
  # algorithms
  libopencv-dev libeigen3-dev
  # daemon: transport, wire format, systemd, camera decode, config, command lines
  libzmq3-dev cppzmq-dev protobuf-compiler libprotobuf-dev libsystemd-dev systemd
  libturbojpeg0-dev libyaml-cpp-dev libcli11-dev
  # the Foxglove WebSocket server (header-only): WebSocket, its event loop, JSON messages
  libwebsocketpp-dev libasio-dev nlohmann-json3-dev
  # tests and benchmarks; opencv-doc ships the real test images (chessboards, Aloe, vtest.avi)
  libgtest-dev libgmock-dev libbenchmark-dev opencv-doc
  # fuzzing and sanitizer runtimes
  clang libclang-rt-14-dev
  # Python client; the package's venv install test and its plotting example
  python3 python3-zmq python3-protobuf python3-numpy
  python3-venv python3-setuptools python3-wheel python3-matplotlib
)

# node and npm run the tests' independent readers (tests/node); any node >= 18 serves, so a
# machine that has one from elsewhere keeps it.
if ! command -v npm >/dev/null 2>&1; then
  PACKAGES+=(nodejs npm)
fi

missing=()
for p in "${PACKAGES[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
    missing+=("$p")
  fi
done

if [ ${#missing[@]} -eq 0 ]; then
  echo "deps: all ${#PACKAGES[@]} packages present"
  exit 0
fi

echo "deps: installing ${missing[*]}"
SUDO=""
if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -qq
$SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
