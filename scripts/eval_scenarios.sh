#!/usr/bin/env bash
# Writes synthetic pouring sequences, runs the pipeline over each under each planner protocol
# (control.yaml) and preset, scores them with stereoflow-eval, and prints a Markdown table.
#
# One seed (default): every scenario at --seed N (1: the reference members), one row per
# scenario, protocol and preset (the table of docs/benchmarks.md).
#   scripts/eval_scenarios.sh [--out DIR] [--seed N] [--presets "default paper"]
#       [--protocols "paper chord"] (default "paper") [--pipeline-extra 'YAML']
# Held-out protocol (docs/algorithms/synthetic_scenes.md): family members 1000-1019 of every
# scenario under both protocols; per scenario and protocol the median and the worst decile
# over seeds of every metric and the share of sequences that meet every bar. Sequences already
# scored in --out are not run again (a long run resumes; delete --out after a code change).
#   scripts/eval_scenarios.sh --heldout [--seeds A-B] [--scenarios "..."] [--protocols "..."]
#       [--presets default] [--jobs N] [--seconds S] [--keep] [--quick] [--out DIR]
#   --quick: the CI subset (water_path and no_flow_moving, seed 1000, 1.5 s each).
# --bin DIR: the tools' directory (default build/daemon/tools).
# --pipeline-extra adds one line of YAML under `pipeline:` (e.g. 'mask: {change:
# {sustain_frames: 0}}') to measure a setting's effect. Needs a build (scripts/build.sh).
# Progress goes to stderr on a terminal only. Exit status 0 when every sequence was scored.
set -euo pipefail
cd "$(dirname "$0")/.."
out=eval-out
presets="default paper"
protocols="paper"
seed=1
extra=""
heldout=0
quick=0
seeds="1000-1019"
scenarios=""
jobs=1
seconds=""
keep=0
set_presets=0
set_protocols=0
bin=build/daemon/tools
while [ $# -gt 0 ]; do
  case "$1" in
    --out) out=$2; shift 2 ;;
    --presets) presets=$2; set_presets=1; shift 2 ;;
    --protocols) protocols=$2; set_protocols=1; shift 2 ;;
    --seed) seed=$2; shift 2 ;;
    --pipeline-extra) extra=$2; shift 2 ;;
    --heldout) heldout=1; shift ;;
    --quick) quick=1; shift ;;
    --seeds) seeds=$2; shift 2 ;;
    --scenarios) scenarios=$2; shift 2 ;;
    --jobs) jobs=$2; shift 2 ;;
    --seconds) seconds=$2; shift 2 ;;
    --keep) keep=1; shift ;;
    --bin) bin=$2; shift 2 ;;
    -h|--help) awk 'NR > 1 && !/^#/ {exit} NR > 1' "$0"; exit 0 ;;
    *) echo "eval_scenarios.sh: unknown option $1" >&2; exit 2 ;;
  esac
done
for t in stereoflow-sim stereoflow-run stereoflow-eval; do
  [ -x "$bin/$t" ] || { echo "eval_scenarios.sh: $bin/$t not built (scripts/build.sh)" >&2; exit 2; }
done
all_scenarios=$("$bin/stereoflow-sim" --list | awk '{print $1}')
if [ "$heldout" = 1 ]; then
  [ "$set_protocols" = 1 ] || protocols="paper chord"
  [ "$set_presets" = 1 ] || presets="default"
  if [ "$quick" = 1 ]; then
    [ -n "$scenarios" ] || scenarios="water_path no_flow_moving"
    seeds="1000-1000"
    [ -n "$seconds" ] || seconds=1.5
  fi
  [ -n "$scenarios" ] || scenarios=$all_scenarios
  case "$seeds" in
    *-*) seed_list=$(seq "${seeds%-*}" "${seeds#*-}") ;;
    *) seed_list=$seeds ;;
  esac
else
  scenarios=$all_scenarios
  seed_list=$seed
fi
for s in $scenarios; do
  echo "$all_scenarios" | grep -qx "$s" || { echo "eval_scenarios.sh: unknown scenario $s" >&2; exit 2; }
done
mkdir -p "$out"
progress() { if [ -t 2 ]; then echo "$@" >&2; fi; }

# One sequence: render it (once; the images do not depend on the protocol), then for each
# protocol and preset run and score it. Held-out sequences are deleted once scored (--keep
# keeps them); their scene.yaml and the scores stay.
unit() {
  local s=$1 n=$2
  local seq="$out/seq/$s/$n"
  [ "$heldout" = 1 ] || seq="$out/seq/$s"
  local secs=()
  [ -n "$seconds" ] && secs=(--seconds "$seconds")
  if [ "$heldout" = 1 ]; then
    # Resume: a held-out sequence scored under every protocol and preset is not run again.
    local pr p scored=1
    for pr in $protocols; do for p in $presets; do
      [ -f "$out/run/$pr/$p/$s/$n/eval.json" ] || scored=0
    done; done
    if [ "$scored" = 1 ]; then progress "scored $s seed $n"; return 0; fi
    [ -d "$seq/left" ] || rm -rf "$seq"  # images deleted: render again
  fi
  if [ ! -f "$seq/truth.csv" ]; then
    "$bin/stereoflow-sim" --scenario "$s" --seed "$n" "${secs[@]}" --out "$seq" 2>/dev/null
  fi
  # The planner knows the receiver: average over the scene's height band (paper IV's z limit).
  local zmin zmax
  zmin=$(awk '/^avg_z_min:/ {print $2}' "$seq/scene.yaml")
  zmax=$(awk '/^avg_z_max:/ {print $2}' "$seq/scene.yaml")
  # The stream model predicts the landing on the receiver's rim plane (the opening's centre z).
  local zrim
  zrim=$(awk '/^  centre:/ {gsub(/[][,]/, " "); print $4; exit}' "$seq/scene.yaml")
  for pr in $protocols; do
    local ctl="$seq/control_$pr.yaml"
    [ -f "$ctl" ] || "$bin/stereoflow-sim" --scenario "$s" --seed "$n" "${secs[@]}" --protocol "$pr" --control-out "$ctl"
    for p in $presets; do
      local cfg="$seq/cfg_$p.yaml"
      {
        printf 'pipeline:\n  preset: %s\n' "$p"
        [ -n "$extra" ] && printf '  %s\n' "$extra"
        printf 'summary:\n  z_min_m: %s\n  z_max_m: %s\n  landing_z_m: %s\n' "$zmin" "$zmax" "$zrim"
      } > "$cfg"
      local run="$out/run/$pr/$p/$s"
      [ "$heldout" = 1 ] && run="$run/$n"
      "$bin/stereoflow-run" "$seq" --out "$run" --config "$cfg" --control "$ctl" --points -q > /dev/null
      local plot=()
      [ "$heldout" = 1 ] || plot=(--plot "$run/trajectory.png")
      "$bin/stereoflow-eval" "$seq" "$run" --json "$run/eval.json" "${plot[@]}" > /dev/null
      [ "$heldout" = 1 ] && [ "$keep" = 0 ] && rm -rf "$run/points"
    done
  done
  if [ "$heldout" = 1 ] && [ "$keep" = 0 ]; then
    rm -rf "$seq/left" "$seq/right" "$seq/truth_points"
  fi
  progress "done $s seed $n"
}
export -f unit progress
export out bin heldout keep seconds protocols presets extra

units=$(for s in $scenarios; do for n in $seed_list; do echo "$s $n"; done; done)
total=$(echo "$units" | wc -l)
progress "eval_scenarios.sh: $total sequences, protocols: $protocols, presets: $presets, $jobs jobs"
echo "$units" | xargs -P "$jobs" -L 1 bash -c 'unit "$@"' _

if [ "$heldout" = 0 ]; then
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
  exit 0
fi

python3 - "$out" "$protocols" "$presets" "$scenarios" $seed_list <<'PY'
# Per scenario, protocol and preset: median and worst decile over seeds of each metric, and
# the share of sequences meeting every bar (docs/algorithms/synthetic_scenes.md, "Held-out").
import json, math, os, sys
out, protocols, presets, scenarios = sys.argv[1], sys.argv[2].split(), sys.argv[3].split(), sys.argv[4].split()
seeds = sys.argv[5:]

def value(r, key):
    v = r[key]
    return None if v < 0 and key != "depth_bias_median_m" else v

# (json key, column, unit scale, worst = high or low, bar test or None)
METRICS = [
    ("recall", "recall", 1, "low", lambda v: v >= 0.95),
    ("false_positive_rate", "FPR", 1, "high", lambda v: v <= 0.02),
    ("horizontal_median_m", "horiz. median (mm)", 1000, "high", lambda v: v <= 0.005),
    ("horizontal_p95_m", "horiz. p95 (mm)", 1000, "high", lambda v: v <= 0.015),
    ("depth_bias_median_m", "abs. depth bias (mm)", 1000, "high", lambda v: abs(v) <= 0.003),
    ("point_precision_median_m", "point precision (mm)", 1000, "high", lambda v: v <= 0.005),
    ("flow_on_latency_p95_s", "flow-on p95 (ms)", 1000, "high", lambda v: v <= 0.100),
    ("flow_off_latency_p95_s", "flow-off p95 (ms)", 1000, "high", lambda v: v <= 0.100),
]

def quantile(v, q):
    v = sorted(v)
    return v[min(len(v) - 1, int(math.floor(q * (len(v) - 1) + 0.5)))]

def meets(name, r):
    """Every bar that applies: the no-flow scenario has FPR only; latencies only with events."""
    if name == "no_flow_moving":
        return r["false_positive_rate"] >= 0 and r["false_positive_rate"] <= 0.02
    for key, _, _, _, bar in METRICS:
        if key.startswith("flow_") and r[key.replace("latency_p95_s", "events")] == 0:
            continue
        if key == "depth_bias_median_m":
            if r["position_frames"] == 0 or not bar(r[key]):
                return False
            continue
        v = r[key]
        if v < 0 or not bar(v):
            return False
    return True

cols = " | ".join(c for _, c, _, _, _ in METRICS)
print(f"Held-out members {seeds[0]}–{seeds[-1]} ({len(seeds)} per scenario); each cell: median / worst decile over seeds.")
print()
print(f"| scenario | protocol | preset | sequences | {cols} | meet every bar |")
print("|---|---|---|---|" + "---|" * len(METRICS) + "---|")
missing = 0
scored = {}  # (scenario, protocol, preset) -> the members' eval.json
for s in scenarios:
    for pr in protocols:
        for p in presets:
            reps = []
            for n in seeds:
                f = os.path.join(out, "run", pr, p, s, n, "eval.json")
                if os.path.exists(f):
                    reps.append(json.load(open(f)))
                else:
                    missing += 1
            scored[(s, pr, p)] = reps
            if not reps:
                continue
            cells = []
            for key, _, scale, worst, _ in METRICS:
                if key == "depth_bias_median_m":
                    vals = [abs(r[key]) for r in reps if r["position_frames"] > 0]
                elif key.startswith("flow_"):
                    vals = [r[key] for r in reps if r[key.replace("latency_p95_s", "events")] > 0]
                else:
                    vals = [r[key] for r in reps if r[key] >= 0]
                if not vals:
                    cells.append("–")
                    continue
                med = quantile(vals, 0.5)
                bad = quantile(vals, 0.1 if worst == "low" else 0.9)
                fmt = "%.3f" if scale == 1 else ("%.0f" if "latency" in key else "%.1f")
                cells.append(f"{fmt % (med * scale)} / {fmt % (bad * scale)}")
            share = sum(meets(s, r) for r in reps) / len(reps)
            print(f"| {s} | {pr} | {p} | {len(reps)} | " + " | ".join(cells) + f" | {share:.2f} |")

# The stream model (docs/algorithms/stream_model.md), where the scene has a continuous stream
# down to the rim (dynamics_scored and stream frames); bars of the stream model's issue.
DYN = [
    ("landing_median_m", "landing median (mm)", 1000, "high", lambda v: v <= 0.005),
    ("landing_p95_m", "landing p95 (mm)", 1000, "high", lambda v: v <= 0.015),
    ("crossing_median_m", "crossing median (mm)", 1000, "high", None),
    ("crossing_p95_m", "crossing p95 (mm)", 1000, "high", None),
    ("lead_min_s", "lead min (ms)", 1000, "low", lambda v: v >= 0.050),
    ("exit_speed_error_median", "exit speed error (%)", 100, "high", lambda v: v <= 0.10),
    ("flow_speed_error_median", "rim speed error (%)", 100, "high", None),
    ("rate_ratio_median", "rate / truth", 1, "high", None),
]
rows = []
for s in scenarios:
    for pr in protocols:
        for p in presets:
            reps = [r for r in scored[(s, pr, p)] if r.get("dynamics_scored") and r.get("stream_frames", 0) > 0]
            if not reps:
                continue
            cells = []
            for key, _, scale, worst, _ in DYN:
                # lead_min_s may be negative (the landing lagged): every finite value counts.
                vals = [r[key] for r in reps if key in r and (r[key] >= 0 or (key == "lead_min_s" and r["lead_events"] > 0))]
                if not vals:
                    cells.append("–")
                    continue
                med = quantile(vals, 0.5)
                bad = quantile(vals, 0.1 if worst == "low" else 0.9)
                fmt = "%.2f" if scale == 1 else ("%.0f" if key == "lead_min_s" else "%.1f")
                cells.append(f"{fmt % (med * scale)} / {fmt % (bad * scale)}")
            frames = sum(r["stream_frames"] for r in reps)
            ballistic = sum(r["ballistic_frames"] for r in reps)
            rows.append(f"| {s} | {pr} | {p} | {len(reps)} | {frames} ({ballistic}) | " + " | ".join(cells) + " |")
if rows:
    print()
    print("Stream model, over the frames with a continuous stream down to the rim; each cell: median / worst decile over seeds.")
    print()
    print("| scenario | protocol | preset | sequences | stream frames (ballistic) | " + " | ".join(c for _, c, _, _, _ in DYN) + " |")
    print("|---|---|---|---|---|" + "---|" * len(DYN))
    print("\n".join(rows))
if missing:
    print(f"\n{missing} sequences were not scored", file=sys.stderr)
    sys.exit(1)
PY
