#!/usr/bin/env python3
"""The mean angular rate (rad/s, sensor axes) over a stretch of a recording where the
sensor stands still: the gyro's bias there.

  scripts/still-rate.py ../shared/data/NAME.csv FROM_S TO_S [FROM_S TO_S ...]
"""

import csv
import math
import statistics
import sys


def main():
    path, bounds = sys.argv[1], [float(x) for x in sys.argv[2:]]
    with open(path) as f:
        rows = [[float(v) for v in r[:7]] for r in list(csv.reader(f))[1:]]
    for a, b in zip(bounds[::2], bounds[1::2]):
        still = [r for r in rows if a <= r[0] < b]
        mean = [statistics.mean(r[i] for r in still) for i in (4, 5, 6)]
        spread = max(statistics.pstdev(r[i] for r in still) for i in (4, 5, 6))
        print(
            f"{a:g}-{b:g} s, {len(still)} samples: rate "
            f"[{mean[0]:.5f}, {mean[1]:.5f}, {mean[2]:.5f}] rad/s "
            f"(norm {math.hypot(*mean):.5f}), largest axis spread {spread:.4f}"
        )


if __name__ == "__main__":
    main()
