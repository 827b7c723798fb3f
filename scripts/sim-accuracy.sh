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
  "$agent" eval "$dir/$seed" --no-magnetometer >> "$dir/gyro.md"
  "$agent" eval "$dir/$seed" --calibration "$dir/cal$seed.json" | grep magnetometer >> "$dir/compass.md"
done
python3 - "$dir" <<'PY'
import sys, collections
d = sys.argv[1]
# columns: recording, engine, heading, strides, distance, closure, final, RMS, distance
# error, truth stances found, final up
def load(name):
    out = collections.defaultdict(list)
    for line in open(f"{d}/{name}"):
        f = [x.strip() for x in line.split("|")[1:-1]]
        if len(f) < 11 or f[0] in ("recording", "") or f[0].startswith("-"):
            continue
        gait = f[0].rsplit("_", 1)[1]
        found = f[9].split("/")
        out[(f[1], gait)].append((float(f[6]), f[0], found[0] == found[1]))
    return out
gyro, compass = load("gyro.md"), load("compass.md")
print("| engine | gait | walks | gyro only, median / max | calibrated compass, median / max | every stance found |")
print("|---|---|---|---|---|---|")
for e in ["ekf", "paper"]:
    for g in ["walk", "fast", "run", "shuffle"]:
        a, b = sorted(gyro[(e, g)]), sorted(compass[(e, g)])
        stances = sum(x[2] for x in a)
        print(f"| {e} | {g} | {len(a)} | {a[len(a)//2][0]:.3f} / {a[-1][0]:.3f} ({a[-1][1]}) | {b[len(b)//2][0]:.3f} / {b[-1][0]:.3f} ({b[-1][1]}) | {stances}/{len(a)} |")
PY
