#!/usr/bin/env python3
"""How the filter engine's noise defaults were chosen, and how optimistic that makes them.

Runs `strider-agent eval DATA --engine ekf` with `STRIDER_FILTER` set to a JSON of the
filter's settings (any subset; the rest are the defaults) and scores the table.

  scripts/filter-search.py search SEED ITERATIONS [--leave-out NAME]
      random search from the settings before the third session (the first line printed),
      each target of issues 2 and 8 that the recordings can meet counted as a penalty;
      prints every improvement. --leave-out drops one truth recording from the score.
  scripts/filter-search.py sweep
      moves each setting the search changed by a quarter either way from the defaults.

Options: --agent BINARY (default target/release/strider-agent), --data DIR (default
../shared/data). Deterministic for a given binary and seed.
"""

import argparse
import json
import math
import os
import random
import statistics
import subprocess

# the plain baseline of ../shared/data/README.md: final error %, RMS error m
BASELINE = {
    "gd32_loop80m_mag": (1.15, 0.43),
    "gd36_outback76m_mag": (3.59, 1.14),
    "gd39_spiral98m_mag": (1.29, 0.72),
    "pyshoe_vicon_20171122_113845": (0.15, 0.07),
    "pyshoe_vicon_20171127_112407": (9.67, 0.89),
}
GD = ["gd32_loop80m_mag", "gd36_outback76m_mag", "gd39_spiral98m_mag"]
# the settings before this search (the defaults of the second session)
START = dict(
    accel_noise=0.2,
    gyro_noise=0.003,
    accel_bias_walk=1e-3,
    gyro_bias_walk=1e-4,
    zupt_sigma_m_s=0.03,
    zupt_lever_m=0.2,
    zupt_rate_margin_rad_s=0.05,
    zaru_sigma_rad_s=0.02,
    tilt_sigma_m_s2=0.5,
    heading_sigma_rad=0.09,
    initial_accel_bias_sigma_m_s2=0.05,
)
LOG_SCALE = {"accel_bias_walk", "gyro_bias_walk"}
# what the search moved, as the defaults now have it
CHOSEN = dict(
    accel_noise=0.25,
    gyro_noise=0.004,
    zupt_sigma_m_s=0.01,
    zupt_rate_margin_rad_s=0.02,
    zaru_sigma_rad_s=0.005,
)


def evaluate(args, settings):
    env = dict(os.environ, STRIDER_FILTER=json.dumps(settings))
    out = subprocess.run(
        [args.agent, "eval", args.data, "--engine", "ekf"],
        env=env,
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    rows = {}
    for line in out.splitlines():
        if not line.startswith("| ") or line.startswith("| recording"):
            continue
        c = [x.strip() for x in line.split("|")[1:-1]]
        key = c[0] + ("/gyro" if c[0] in rows else "")
        num = lambda s: float(s) if s else None
        rows[key] = dict(final=num(c[6]), rms=num(c[7]), closure=num(c[5]), dist=num(c[8]), found=c[9])
    return rows


def cost(rows, leave_out=None):
    """Penalty (targets missed, weighted by how far) and the score to minimise."""
    truth = [k for k in BASELINE if k != leave_out]
    pen = 0.0
    for k in truth:
        base_final, base_rms = BASELINE[k]
        for run in [k, k + "/gyro"] if k in GD else [k]:
            r = rows[run]
            pen += 10 * max(0, r["final"] - 0.97 * base_final) + 10 * max(0, r["rms"] - 0.97 * base_rms)
    if leave_out != "pyshoe_vicon_20171122_113845":
        r = rows["pyshoe_vicon_20171122_113845"]
        pen += 100 * max(0, r["final"] - 0.145) + 100 * max(0, r["rms"] - 0.068)
    pen += 50 * max(0, rows["ngimu_short_loop25m"]["closure"] - 0.075)
    pen += 20 * max(0, rows["openshoe_fig8_820hz"]["closure"] - 0.92)
    for k in GD:
        pen += 5 * max(0, abs(rows[k]["dist"]) - 1.9)
        found, of = rows[k]["found"].split("/")
        pen += 5 * (found != of)
    finals = [rows[k]["final"] for k in truth]
    pen += 10 * max(0, statistics.median(finals) - 0.35) + 10 * max(0, max(finals) - 1.2)
    score = (
        sum(finals) / len(finals)
        + 0.2 * rows["gd39_spiral98m_mag/gyro"]["final"]
        + 0.5 * rows["openshoe_fig8_820hz"]["closure"]
        + 2 * rows["ngimu_short_loop25m"]["closure"]
    )
    return 10 * pen + score, pen


def line(rows):
    g = lambda k, f: rows[k][f]
    return (
        f"gd32 {g('gd32_loop80m_mag', 'final')} gd36 {g('gd36_outback76m_mag', 'final')} "
        f"gd39 {g('gd39_spiral98m_mag', 'final')} (gyro {g('gd39_spiral98m_mag/gyro', 'final')}, "
        f"distance {g('gd39_spiral98m_mag', 'dist')}) ngimu {g('ngimu_short_loop25m', 'closure')} "
        f"openshoe {g('openshoe_fig8_820hz', 'closure')} "
        f"pyshoe normal {g('pyshoe_vicon_20171122_113845', 'final')} / {g('pyshoe_vicon_20171122_113845', 'rms')} m "
        f"fast {g('pyshoe_vicon_20171127_112407', 'final')}"
    )


def search(args):
    rng = random.Random(args.seed)
    best = dict(START)
    rows = evaluate(args, best)
    best_cost, pen = cost(rows, args.leave_out)
    print("start", round(best_cost, 4), round(pen, 4), line(rows), flush=True)
    for it in range(args.iterations):
        cand = dict(best)
        for k in rng.sample(list(START), rng.choice([1, 1, 2, 3])):
            cand[k] = best[k] * math.exp(rng.gauss(0, 1.0 if k in LOG_SCALE else 0.35))
        rows = evaluate(args, cand)
        c, pen = cost(rows, args.leave_out)
        if c < best_cost:
            best, best_cost = cand, c
            shown = json.dumps({k: round(v, 5) for k, v in best.items()})
            print(it, round(c, 4), round(pen, 4), line(rows), shown, flush=True)


def sweep(args):
    rows = evaluate(args, {})
    print("defaults:", line(rows))
    for k, v in CHOSEN.items():
        for f in (0.75, 1.25):
            rows = evaluate(args, {k: v * f})
            truth = [rows[n]["final"] for n in BASELINE]
            print(f"{k} x{f}: largest final {max(truth)} | {line(rows)}")


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--agent", default="target/release/strider-agent")
    p.add_argument("--data", default="../shared/data")
    sub = p.add_subparsers(dest="mode", required=True)
    s = sub.add_parser("search")
    s.add_argument("seed", type=int)
    s.add_argument("iterations", type=int)
    s.add_argument("--leave-out", choices=list(BASELINE))
    sub.add_parser("sweep")
    args = p.parse_args()
    search(args) if args.mode == "search" else sweep(args)


if __name__ == "__main__":
    main()
