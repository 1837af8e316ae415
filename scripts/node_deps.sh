#!/usr/bin/env bash
# Installs the npm packages that tests check stereoflow's files with, readers that are not ours
# (tests/node/package.json: @mcap/core, @foxglove/schemas, protobufjs), into BUILD/node.
# Usage: scripts/node_deps.sh [BUILD_DIR]   (default build; scripts/test.sh runs it)
set -euo pipefail
cd "$(dirname "$0")/.."
dir="${1:-build}/node"
if ! command -v npm >/dev/null 2>&1; then
  echo "node_deps: npm is not installed (scripts/deps.sh installs it)" >&2
  exit 1
fi
mkdir -p "$dir"
if cmp -s tests/node/package.json "$dir/package.json" && [ -f "$dir/node_modules/.package-lock.json" ]; then
  echo "node_deps: up to date in $dir"
  exit 0
fi
cp tests/node/package.json "$dir/package.json"
# No install scripts: the packages are read by node, nothing is built.
(cd "$dir" && npm install --no-audit --no-fund --ignore-scripts --loglevel=error)
echo "node_deps: installed in $dir"
