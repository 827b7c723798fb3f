#!/usr/bin/env python3
"""Choose the tracker's defaults on part of the recordings, score them on the rest.

  cargo build --release -p strider-agent
  scripts/cross-validate.py ../shared/data ../shared/corpus [--folds 5] [--random N]

Every candidate setting tracks every recording once (`strider-agent eval --format json --config ...`, the filter engine, the
magnetometer where a recording has one). Then, for each of k folds (the recordings of each
class dealt round the folds after a seeded shuffle), the candidate with the lowest
objective on the other folds is chosen and scored on the held-out fold. The held-out
scores of all folds together are the cross-validated figures: what a setting chosen this
way gives on recordings it was not chosen on. The in-sample figures are those of the one
candidate that is best on all recordings.

The candidates are the defaults and their neighbours: each setting of SPACE below moved to
each of its other values, the rest left at the defaults (a few dozen candidates; with
--random N, also N random picks from the whole of SPACE, which on 58 recordings overfits:
the held-out figures say by how much).

The objective is what the accuracy targets ask of each class (issue 14), on a log scale so
that halving an error counts the same in every class: the mean over the classes that have
a target of log2(median / target), plus a quarter of how far (log2) the hallway classes'
worst recordings are over their "none over" bounds, plus a quarter of the mean over
recordings of how far (log2) each is worse than the plain baseline of its folder's README.

Standard library only. Prints markdown: the per-class table, which candidate each fold
chose, and the in-sample best candidate's settings.
"""

import argparse
import json
import math
import os
import random
import re
import statistics
import subprocess
import sys

# class -> (metric, target): final error % of the truth path, or RMS error m
TARGETS = {
    "hallway walk": ("final_error_pct", 0.6),
    "hallway run": ("final_error_pct", 1.0),
    "motion capture walk": ("final_error_pct", 0.12),
    "motion capture run": ("final_error_pct", 0.4),
    "motion capture mixed": ("final_error_pct", 0.4),
    "motion capture crawl": ("rms_m", 0.20),
    "motion capture slow": ("rms_m", 0.05),
}

# classes whose every recording has a bound too: "none over"
LARGEST = {"hallway walk": 2.0, "hallway run": 3.0}

# the settings searched, as JSON merge-patch paths and the values tried (the defaults'
# own value among them, where it is one of the grid's)
SPACE = {
    "stance.adaptive.floor_ratio": [1.6, 2.0, 2.5, 3.0],
    "stance.adaptive.min_rad_s": [0.7, 0.9, 1.1],
    "stance.adaptive.max_rad_s": [3.0, 4.0, 5.0],
    "stance.adaptive.gentle_ratio": [0.1, 0.15, 0.2],
    "stance.adaptive.smoothing_s": [0.01, 0.015, 0.02],
    "stance.adaptive.accel_scale_m_s2": [5.0, 10.0, 20.0],
    "stance.adaptive.peak_cap_ratio": [0.3, 0.35, 0.45],
    "stance.min_stance_s": [0.03, 0.04, 0.05, 0.06],
    "filter.zv_gate_m_s": [0.0, 0.5],
    "filter.zv_gate_escape": [0.6, 0.75, 0.9],
    "filter.min_swing_peak_ratio": [0.0, 0.3],
    "filter.saturation_sigma_rad_s": [0.0, 5.0, 10.0, 20.0],
    "filter.accel_noise": [0.15, 0.25, 0.4],
    "filter.gyro_noise": [0.002, 0.004, 0.008],
    "filter.zupt_lever_m": [0.1, 0.2, 0.3],
    "filter.zupt_rate_margin_rad_s": [0.02, 0.05, 0.1, 0.2],
    "filter.roll_height_m": [0.0, 0.03, 0.045, 0.06, 0.08],
    "building.sigma_rad": [0.0, 0.1, 0.15, 0.25],
    "building.straight_strides": [2, 3, 4],
    "building.straight_tolerance_rad": [0.05, 0.1, 0.15],
    "building.gate_rad": [0.1, 0.17, 0.25],
    "building.turn_strides": [0, 3, 4, 5],
    "building.turn_tolerance_rad": [0.035, 0.07, 0.1],
}


def defaults_of(agent):
    """The agent's default value of every setting in SPACE (building.sigma_rad: 0 when off)."""
    out = subprocess.run([agent, "config"], capture_output=True, text=True)
    cfg = json.loads(out.stdout) if out.returncode == 0 else {}
    values = {}
    for path in SPACE:
        node = cfg
        for k in path.split("."):
            node = node.get(k) if isinstance(node, dict) else None
        values[path] = node
    if cfg.get("building", {}).get("enabled") is False:
        values["building.sigma_rad"] = 0.0
    return values


def patch_of(choice):
    """A JSON merge patch from {path: value}; building.sigma_rad 0 switches it off."""
    patch = {}
    for path, value in choice.items():
        if path == "building.sigma_rad":
            b = patch.setdefault("building", {})
            b["enabled"] = value > 0
            if value > 0:
                b["sigma_rad"] = value
            continue
        node = patch
        keys = path.split(".")
        for k in keys[:-1]:
            node = node.setdefault(k, {})
        node[keys[-1]] = value
    return patch


def run_eval(agent, dirs, patch):
    env = dict(os.environ)
    env["STRIDER_CONFIG"] = json.dumps(patch)
    cmd = [agent, "eval", *dirs, "--format", "json", "--engine", "ekf"]
    p = subprocess.run(cmd, capture_output=True, text=True, env=env)
    rows, seen = {}, set()
    for line in p.stdout.splitlines():
        r = json.loads(line)
        if r["recording"] in seen:
            continue  # the first run of a recording is the default one (magnetometer on)
        seen.add(r["recording"])
        rows[r["recording"]] = r
    return rows


def baselines(dirs):
    """recording -> (final %, RMS m) of the plain baseline, from each folder's README."""
    out = {}
    for d in dirs:
        path = os.path.join(d, "README.md")
        if not os.path.exists(path):
            continue
        header = None
        for line in open(path, encoding="utf-8"):
            cells = [c.strip() for c in line.strip().strip("|").split("|")]
            if len(cells) < 3:
                header = None
                continue
            if cells[0] == "recording":
                header = cells
                continue
            if header is None or set(cells[0]) <= {"-"}:
                continue
            cols = {h: i for i, h in enumerate(header)}
            fin = cols.get("baseline final %", cols.get("final error %"))
            rms = cols.get("baseline RMS m", cols.get("RMS error m"))
            if fin is None or rms is None:
                continue

            def num(s):
                m = re.match(r"^-?[0-9.]+", s)
                return float(m.group(0)) if m else None

            f, r = num(cells[fin]), num(cells[rms])
            if cells[fin] == "fails":
                f, r = math.inf, math.inf
            if f is not None or r is not None:
                out[cells[0]] = (f, r)
    return out


def metric(row, name):
    v = row.get(name)
    return None if v is None else float(v)


def objective(rows, names, base):
    if any("error" in rows[n] for n in names):
        return math.inf
    terms, over = [], []
    for cls, (m, target) in TARGETS.items():
        vals = [metric(rows[n], m) for n in names if rows[n]["class"] == cls]
        vals = [v for v in vals if v is not None]
        if vals:
            terms.append(math.log2(max(statistics.median(vals), 1e-6) / target))
            if cls in LARGEST:
                over.append(max(0.0, math.log2(max(vals) / LARGEST[cls])))
    worse = []
    for n in names:
        cls = rows[n]["class"]
        b = base.get(n)
        if cls not in TARGETS or b is None:
            continue
        m = TARGETS[cls][0]
        v, ref = metric(rows[n], m), b[0] if m == "final_error_pct" else b[1]
        if v is not None and ref is not None and math.isfinite(ref) and ref > 0:
            worse.append(max(0.0, math.log2(max(v, 1e-6) / ref)))
    mean = lambda v: statistics.mean(v) if v else 0.0
    return statistics.mean(terms) + 0.25 * mean(over) + 0.25 * mean(worse)


def folds_of(rows, k, seed):
    rng = random.Random(seed)
    by_class = {}
    for n, r in sorted(rows.items()):
        by_class.setdefault(r["class"], []).append(n)
    folds = [[] for _ in range(k)]
    i = 0
    for cls in sorted(by_class):
        names = by_class[cls]
        rng.shuffle(names)
        for n in names:
            folds[i % k].append(n)
            i += 1
    return folds


def class_medians(rows_of_name):
    out = {}
    for cls, (m, _) in TARGETS.items():
        vals = [metric(r, m) for r in rows_of_name if r["class"] == cls]
        vals = [v for v in vals if v is not None]
        if vals:
            out[cls] = (statistics.median(vals), max(vals), len(vals))
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("dirs", nargs="+")
    ap.add_argument("--agent", default="target/release/strider-agent")
    ap.add_argument("--folds", type=int, default=5)
    ap.add_argument("--random", type=int, default=0)
    ap.add_argument("--seed", type=int, default=14)
    args = ap.parse_args()
    rng = random.Random(args.seed)
    defaults = defaults_of(args.agent)
    candidates = [{}]
    for path, values in SPACE.items():
        for v in values:
            if v != defaults.get(path):
                candidates.append({path: v})
    for _ in range(args.random):
        candidates.append({p: rng.choice(v) for p, v in SPACE.items()})
    base = baselines(args.dirs)
    results = []
    for i, choice in enumerate(candidates):
        results.append(run_eval(args.agent, args.dirs, patch_of(choice)))
        print(f"candidate {i + 1}/{len(candidates)}", file=sys.stderr, end="\r")
    print(file=sys.stderr)
    names = sorted(results[0])
    folds = folds_of(results[0], args.folds, args.seed)
    held_out, chosen = {}, []
    for k, test in enumerate(folds):
        train = [n for n in names if n not in test]
        best = min(range(len(candidates)), key=lambda c: objective(results[c], train, base))
        chosen.append(best)
        for n in test:
            held_out[n] = results[best][n]
    best_all = min(range(len(candidates)), key=lambda c: objective(results[c], names, base))
    ins = class_medians([results[best_all][n] for n in names])
    cv = class_medians([held_out[n] for n in names])
    dflt = class_medians([results[0][n] for n in names])
    print("| class | n | target | defaults: median (largest) | in-sample best: median (largest) | cross-validated: median (largest) |")
    print("|---|---|---|---|---|---|")
    for cls, (m, target) in TARGETS.items():
        if cls not in cv:
            continue
        unit = "%" if m == "final_error_pct" else "m"
        cell = lambda t: f"{t[cls][0]:.3f} ({t[cls][1]:.3f})"
        print(f"| {cls} | {cv[cls][2]} | {target} {unit} | {cell(dflt)} | {cell(ins)} | {cell(cv)} |")
    print()
    print(f"objective: defaults {objective(results[0], names, base):.3f}, "
          f"in-sample best {objective(results[best_all], names, base):.3f}, "
          f"held out {objective(held_out, names, base):.3f}")
    print(f"candidates chosen by the folds: {[json.dumps(patch_of(candidates[c])) for c in chosen]}")
    print(f"best on all: `{json.dumps(patch_of(candidates[best_all]))}` ({{}} is the defaults)")


if __name__ == "__main__":
    main()
