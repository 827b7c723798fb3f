#!/usr/bin/env python3
"""Stride by stride against footprint truth: where a walk's distance error comes from.

  strider-agent track ../shared/data/NAME.csv -o track.csv
  scripts/stride-compare.py track.csv ../shared/data/NAME_truth.csv [--split STRIDE] [--by-axis]

Pairs each truth footprint with the stance it falls in (the last track row that starts
before it), then sums truth and estimated stride lengths by stride length and by turn
(the change of the truth's stride direction, over 30 degrees is a turn). --split also sums
the strides up to that truth stride and after it separately; --by-axis also sums the strides
of 0.9 m or more by the truth grid's axis they run along (within 20 degrees of x or y).
"""

import argparse
import csv
import math


def read(path):
    with open(path) as f:
        return list(csv.DictReader(f))


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("track")
    p.add_argument("truth")
    p.add_argument("--split", type=int)
    p.add_argument("--by-axis", action="store_true")
    args = p.parse_args()
    est = [(float(r["t_s"]), float(r["north_m"]), -float(r["east_m"])) for r in read(args.track)]
    truth = [(float(r["t_s"]), float(r["x"]), float(r["y"])) for r in read(args.truth)]
    # a truth footprint's time is the last sample of its stance, a track row's the first:
    # the stance is the last row that starts before it
    pairs = [(t, max((e for e in est if e[0] <= t[0]), key=lambda e: e[0])) for t in truth]
    groups = {}
    prev_dir = None
    for i in range(1, len(pairs)):
        (t0, e0), (t1, e1) = pairs[i - 1], pairs[i]
        lt = math.hypot(t1[1] - t0[1], t1[2] - t0[2])
        le = math.hypot(e1[1] - e0[1], e1[2] - e0[2])
        direction = math.atan2(t1[2] - t0[2], t1[1] - t0[1])
        turn = 0.0 if prev_dir is None else (direction - prev_dir + math.pi) % (2 * math.pi) - math.pi
        prev_dir = direction
        size = "under 1 m" if lt < 1.0 else ("1 to 1.3 m" if lt < 1.3 else "1.3 m or more")
        shape = "turn" if abs(turn) > math.radians(30) else "straight"
        keys = [(size, shape), ("all", "")]
        if args.split is not None:
            keys.append(("up to stride %d" % args.split if i <= args.split else "after it", ""))
        if args.by_axis and lt >= 0.9:
            along = math.degrees(direction) % 180
            axis = "x" if along < 20 or along > 160 else ("y" if 70 < along < 110 else "between")
            keys.append(("0.9 m or more along", axis))
        for k in keys:
            g = groups.setdefault(k, [0, 0.0, 0.0])
            g[0] += 1
            g[1] += lt
            g[2] += le
    print("| strides | count | truth m | estimate m | difference m | % | per stride m |")
    print("|---|---|---|---|---|---|---|")
    for (a, b), (n, lt, le) in sorted(groups.items()):
        print(f"| {a} {b} | {n} | {lt:.2f} | {le:.2f} | {le - lt:.3f} | {100 * (le / lt - 1):.2f} | {(le - lt) / n:.4f} |")


if __name__ == "__main__":
    main()
