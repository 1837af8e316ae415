#!/usr/bin/env bash
# The main job: installs what is missing, builds, and runs stereoflow on the built-in synthetic
# pouring scene (the default when no camera is configured).
#   1. writes a synthetic pouring sequence with ground truth (water moved along the paper's path),
#   2. runs the offline pipeline over it and scores it against the truth,
#   3. writes the paper's Fig. 4 view (average flow x/y over time) as a PNG.
# Usage: scripts/demo.sh [--scenario NAME] [--seconds S] [--out DIR]
set -euo pipefail
cd "$(dirname "$0")/.."

scenario=water_path
seconds=""
out=demo-out
while [ $# -gt 0 ]; do
  case "$1" in
    --scenario) scenario=$2; shift 2 ;;
    --seconds) seconds=$2; shift 2 ;;
    --out) out=$2; shift 2 ;;
    -h|--help) sed -n '2,8p' "$0"; exit 0 ;;
    *) echo "demo.sh: unknown option $1" >&2; exit 2 ;;
  esac
done

scripts/deps.sh
scripts/build.sh
bin=build/daemon/tools
rm -rf "$out/seq" "$out/run"
mkdir -p "$out"
echo "== synthetic scene: $scenario"
"$bin/stereoflow-sim" --scenario "$scenario" --seed 1 --out "$out/seq" ${seconds:+--seconds "$seconds"}
echo "== offline pipeline"
"$bin/stereoflow-run" "$out/seq" --out "$out/run" --points
echo "== evaluation against ground truth"
"$bin/stereoflow-eval" "$out/seq" "$out/run" --plot "$out/trajectory.png" --json "$out/eval.json"
echo "== done: $out/trajectory.png, $out/run/results.csv"
