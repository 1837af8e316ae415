#!/usr/bin/env bash
# Writes every synthetic pouring scenario, runs the pipeline over each under each planner
# protocol (control.yaml) and preset, scores it, and prints the Markdown table of
# docs/benchmarks.md.
# Usage: scripts/eval_scenarios.sh [--out DIR] [--presets "default paper"] [--seed N]
#        [--protocols "paper chord"] (the planner's ROI protocols, default "paper")
#        [--pipeline-extra 'YAML'] (one-line YAML added under `pipeline:`, e.g.
#        'mask: {change: {sustain_frames: 0}}' to measure a setting's effect)
# Needs a build (scripts/build.sh). Takes a few minutes on 2 cores per protocol.
set -euo pipefail
cd "$(dirname "$0")/.."
out=eval-out
presets="default paper"
protocols="paper"
seed=1
extra=""
while [ $# -gt 0 ]; do
  case "$1" in
    --out) out=$2; shift 2 ;;
    --presets) presets=$2; shift 2 ;;
    --protocols) protocols=$2; shift 2 ;;
    --seed) seed=$2; shift 2 ;;
    --pipeline-extra) extra=$2; shift 2 ;;
    -h|--help) sed -n '2,9p' "$0"; exit 0 ;;
    *) echo "eval_scenarios.sh: unknown option $1" >&2; exit 2 ;;
  esac
done
bin=build/daemon/tools
mkdir -p "$out"
scenarios=$("$bin/stereoflow-sim" --list | awk '{print $1}')
for s in $scenarios; do
  seq="$out/seq/$s"
  if [ ! -f "$seq/truth.csv" ]; then
    "$bin/stereoflow-sim" --scenario "$s" --seed "$seed" --out "$seq" 2>/dev/null
  fi
  # The planner knows the receiver: average over the scene's height band (paper IV's z limit).
  zmin=$(awk '/^avg_z_min:/ {print $2}' "$seq/scene.yaml")
  zmax=$(awk '/^avg_z_max:/ {print $2}' "$seq/scene.yaml")
  for pr in $protocols; do
    # The images do not depend on the protocol; only the planner's requests do.
    ctl="$seq/control_$pr.yaml"
    [ -f "$ctl" ] || "$bin/stereoflow-sim" --scenario "$s" --seed "$seed" --protocol "$pr" --control-out "$ctl"
    for p in $presets; do
      cfg="$out/cfg_${p}_$s.yaml"
      {
        printf 'pipeline:\n  preset: %s\n' "$p"
        [ -n "$extra" ] && printf '  %s\n' "$extra"
        printf 'summary:\n  z_min_m: %s\n  z_max_m: %s\n' "$zmin" "$zmax"
      } > "$cfg"
      run="$out/run/$pr/$p/$s"
      "$bin/stereoflow-run" "$seq" --out "$run" --config "$cfg" --control "$ctl" --points -q > /dev/null
      "$bin/stereoflow-eval" "$seq" "$run" --json "$run/eval.json" --plot "$run/trajectory.png" > /dev/null
    done
  done
done
python3 - "$out" "$protocols" $presets <<'PY'
import json, sys, os
out, protocols, presets = sys.argv[1], sys.argv[2].split(), sys.argv[3:]
print("| scenario | protocol | preset | recall | FP rate | horiz. median / p95 (mm) | vert. median (mm) | depth bias (mm) | point precision median (mm) | coverage | flow-on / off latency p95 (ms) |")
print("|---|---|---|---|---|---|---|---|---|---|---|")
for s in sorted(os.listdir(os.path.join(out, "seq"))):
    for pr in protocols:
        for p in presets:
            f = os.path.join(out, "run", pr, p, s, "eval.json")
            if not os.path.exists(f):
                continue
            r = json.load(open(f))
            mm = lambda v: "–" if v < 0 else "%.1f" % (1000 * v)
            ms = lambda v: "–" if v < 0 else "%.0f" % (1000 * v)
            rate = lambda v: "–" if v < 0 else "%.3f" % v
            print(f"| {s} | {pr} | {p} | {rate(r['recall'])} | {rate(r['false_positive_rate'])} | "
                  f"{mm(r['horizontal_median_m'])} / {mm(r['horizontal_p95_m'])} | {mm(r['vertical_median_m'])} | "
                  f"{'–' if r['position_frames'] == 0 else '%+.1f' % (1000 * r['depth_bias_median_m'])} | "
                  f"{mm(r['point_precision_median_m'])} | {rate(r['coverage'])} | "
                  f"{ms(r['flow_on_latency_p95_s'])} / {ms(r['flow_off_latency_p95_s'])} |")
PY
