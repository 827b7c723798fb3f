#!/usr/bin/env python3
"""Writes an hour-long 200 Hz walk by concatenating the 200 Hz recordings of
../shared/data (gd32, gd36, gd39, pyshoe_vicon_*) end to end, with their clocks
shifted so time keeps increasing. Magnetometer columns are dropped (not every
recording has them). Used to time `strider-agent track` and to measure its peak
memory (see README.md, "Speed").

usage: scripts/hour-walk.py [DATA_DIR] OUTPUT.csv
"""
import sys
from pathlib import Path

args = sys.argv[1:]
data = Path(args[0]) if len(args) == 2 else Path(__file__).resolve().parents[2] / "shared" / "data"
out = Path(args[-1])
names = ["gd32_loop80m_mag", "gd36_outback76m_mag", "gd39_spiral98m_mag",
         "pyshoe_vicon_20171122_113845", "pyshoe_vicon_20171127_112407"]
if not data.is_dir():
    sys.exit(f"{data} is missing: the recordings are needed to build the hour-long walk")
recordings = []
for name in names:
    lines = (data / f"{name}.csv").read_text().splitlines()[1:]
    recordings.append([l.split(",")[:7] for l in lines])
target_s, offset, written = 3600.0, 0.0, 0
with out.open("w") as f:
    f.write("t_s,ax,ay,az,gx,gy,gz\n")
    while offset < target_s:
        for rows in recordings:
            last = 0.0
            for r in rows:
                t = float(r[0]) + offset
                last = t
                f.write(f"{t:.6f}," + ",".join(r[1:]) + "\n")
                written += 1
            offset = last + 0.005
            if offset >= target_s:
                break
print(f"{out}: {written} samples, {offset:.0f} s", file=sys.stderr)
