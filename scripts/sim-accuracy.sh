#!/usr/bin/env bash
# Every built-in path at every gait with MEMS errors, three simulated devices (seeds),
# tracked by both engines on the gyro alone and with a compass calibrated from that
# device's own turning session; prints the median and largest final error (%, best
# rotation about the start) per engine and gait.
# Used for the table in docs/accuracy.md.  usage: scripts/sim-accuracy.sh [AGENT_BINARY]
set -euo pipefail
agent=${1:-target/release/strider-agent}
dir=$(mktemp -d)
trap 'rm -rf "$dir"' EXIT
for seed in 1 2 3; do
  mkdir -p "$dir/$seed"
  for p in square rectangle j track stairs figure8; do
    for g in walk fast run shuffle; do
      "$agent" simulate --path "$p" --gait "$g" --errors mems --seed "$seed" \
        -o "$dir/$seed/${p}_${g}.csv" --truth "$dir/$seed/${p}_${g}_truth.csv" 2> /dev/null
    done
  done
  "$agent" simulate --path calibration-turns --errors mems --seed "$seed" -o "$dir/turns$seed.csv" 2> /dev/null
  "$agent" calibrate "$dir/turns$seed.csv" -o "$dir/cal$seed.json" 2> /dev/null
  "$agent" eval "$dir/$seed" --no-magnetometer --format json >> "$dir/gyro.jsonl"
  "$agent" eval "$dir/$seed" --calibration "$dir/cal$seed.json" --format json >> "$dir/compass.jsonl"
done
python3 - "$dir" <<'PY'
import sys, collections, json
d = sys.argv[1]
def load(name, magnetometer):
    out = collections.defaultdict(list)
    for line in open(f"{d}/{name}"):
        r = json.loads(line)
        if r.get("final_error_pct") is None or r["magnetometer"] != magnetometer:
            continue
        gait = r["recording"].rsplit("_", 1)[1]
        found = r.get("truth_found") == r.get("truth_stances")
        out[(r["engine"], gait)].append((r["final_error_pct"], r["recording"], found))
    return out
gyro, compass = load("gyro.jsonl", False), load("compass.jsonl", True)
print("| engine | gait | walks | gyro only, median / max | calibrated compass, median / max | every stance found |")
print("|---|---|---|---|---|---|")
for e in ["ekf", "paper"]:
    for g in ["walk", "fast", "run", "shuffle"]:
        a, b = sorted(gyro[(e, g)]), sorted(compass[(e, g)])
        stances = sum(x[2] for x in a)
        print(f"| {e} | {g} | {len(a)} | {a[len(a)//2][0]:.3f} / {a[-1][0]:.3f} ({a[-1][1]}) | {b[len(b)//2][0]:.3f} / {b[-1][0]:.3f} ({b[-1][1]}) | {stances}/{len(a)} |")
PY
