#!/usr/bin/env bash
# Every built-in path at every gait with MEMS errors, two simulated devices, tracked on the
# gyro alone and with a compass calibrated from that device's own turning session; prints
# the median and largest final error (%, best rotation about the start) per gait.
# Used for the table in docs/accuracy.md.  usage: scripts/sim-accuracy.sh [AGENT_BINARY]
set -euo pipefail
agent=${1:-target/release/strider-agent}
dir=$(mktemp -d)
trap 'rm -rf "$dir"' EXIT
for seed in 1 2; do
  mkdir -p "$dir/$seed"
  for p in square rectangle j track stairs figure8; do
    for g in walk fast run shuffle; do
      "$agent" simulate --path "$p" --gait "$g" --errors mems --seed "$seed" \
        -o "$dir/$seed/${p}_${g}.csv" --truth "$dir/$seed/${p}_${g}_truth.csv" 2> /dev/null
    done
  done
  "$agent" simulate --path calibration-turns --errors mems --seed "$seed" -o "$dir/turns$seed.csv" 2> /dev/null
  "$agent" calibrate "$dir/turns$seed.csv" -o "$dir/cal$seed.json" 2> /dev/null
  "$agent" eval "$dir/$seed" --no-magnetometer >> "$dir/gyro.md"
  "$agent" eval "$dir/$seed" --calibration "$dir/cal$seed.json" | grep magnetometer >> "$dir/compass.md"
done
python3 - "$dir" <<'PY'
import sys, collections
d = sys.argv[1]
def load(name):
    out = collections.defaultdict(list)
    for line in open(f"{d}/{name}"):
        f = line.split("|")
        if len(f) < 10 or not f[1].strip() or f[1].strip() == "recording" or f[1].startswith("-"):
            continue
        gait = f[1].strip().rsplit("_", 1)[1]
        found = f[9].strip().split("/")
        out[gait].append((float(f[6]), f[1].strip(), found[0] == found[1]))
    return out
gyro, compass = load("gyro.md"), load("compass.md")
print("| gait | walks | gyro only, median / max | calibrated compass, median / max | every stance found |")
print("|---|---|---|---|---|")
for g in ["walk", "fast", "run", "shuffle"]:
    a, b = sorted(gyro[g]), sorted(compass[g])
    stances = sum(x[2] for x in a)
    print(f"| {g} | {len(a)} | {a[len(a)//2][0]:.3f} / {a[-1][0]:.3f} ({a[-1][1]}) | {b[len(b)//2][0]:.3f} / {b[-1][0]:.3f} ({b[-1][1]}) | {stances}/{len(a)} |")
PY
