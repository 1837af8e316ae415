#!/usr/bin/env bash
# The main job: installs what is missing, builds, and runs stereoflow on the built-in synthetic
# pouring scene (the default when no camera is configured).
#   1. starts stereoflowd on the synthetic scene (no camera configured), shows `stereoflowctl
#      watch` for a few seconds, writes the snapshot (paper Fig. 3) and plot (Fig. 4) PNGs, and
#      stops the daemon;
#   2. writes a synthetic pouring sequence with ground truth, runs the offline pipeline over it,
#      scores it against the truth and plots the trajectory with the truth underneath.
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
    -h|--help) sed -n '2,10p' "$0"; exit 0 ;;
    *) echo "demo.sh: unknown option $1" >&2; exit 2 ;;
  esac
done

scripts/deps.sh
scripts/build.sh
bin=build/daemon/tools
rm -rf "$out/seq" "$out/run"
mkdir -p "$out"

echo "== live: stereoflowd on the synthetic scene '$scenario'"
sock=$(mktemp -d)
cat > "$sock/stereoflowd.yaml" <<YAML
cameras:
  left: {source: synthetic, scenario: $scenario, seed: 1}
  right: {source: synthetic, scenario: $scenario, seed: 1}
api:
  pub_endpoint: ipc://$sock/pub
  control_endpoint: ipc://$sock/control
service:
  recordings_dir: $sock/recordings
# What a planner knows about this scene: the receiver stands at the origin, so the static ROI
# is the space above it below the source container, and the average uses the band above the rim.
roi:
  boxes: [{min: [-0.12, -0.12, 0.0], max: [0.12, 0.12, 0.22]}]
summary: {z_min_m: 0.10, z_max_m: 0.19}
YAML
build/daemon/service/stereoflowd --config "$sock/stereoflowd.yaml" 2> "$out/stereoflowd.log" &
daemon=$!
trap 'kill -TERM $daemon 2>/dev/null || true; rm -rf "$sock"' EXIT
ctl=(build/client/stereoflowctl --pub "ipc://$sock/pub" --control "ipc://$sock/control")
for _ in $(seq 50); do "${ctl[@]}" status > /dev/null 2>&1 && break; sleep 0.2; done
"${ctl[@]}" watch --seconds 5
"${ctl[@]}" status
"${ctl[@]}" snapshot "$out/snapshot.png"
"${ctl[@]}" plot "$out/live_plot.png" --seconds 4 --target 0,0,0.09 --radius-m 0.05
kill -TERM $daemon
wait $daemon || true
trap 'rm -rf "$sock"' EXIT
echo "   wrote $out/snapshot.png and $out/live_plot.png (daemon log: $out/stereoflowd.log)"

echo "== offline: synthetic sequence with ground truth: $scenario"
"$bin/stereoflow-sim" --scenario "$scenario" --seed 1 --out "$out/seq" ${seconds:+--seconds "$seconds"}
echo "== offline pipeline"
zmin=$(awk '/^avg_z_min:/ {print $2}' "$out/seq/scene.yaml")
zmax=$(awk '/^avg_z_max:/ {print $2}' "$out/seq/scene.yaml")
printf 'summary:\n  z_min_m: %s\n  z_max_m: %s\n' "$zmin" "$zmax" > "$out/run.yaml"
"$bin/stereoflow-run" "$out/seq" --out "$out/run" --points --config "$out/run.yaml"
echo "== evaluation against ground truth"
"$bin/stereoflow-eval" "$out/seq" "$out/run" --plot "$out/trajectory.png" --json "$out/eval.json"
echo "== done: $out/snapshot.png, $out/live_plot.png, $out/trajectory.png, $out/run/results.csv"
