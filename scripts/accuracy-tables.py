#!/usr/bin/env python3
"""The per-recording tables of docs/accuracy.md, from `eval`'s JSON lines.

  cargo build --release -p strider-agent
  target/release/strider-agent eval ../shared/data ../shared/corpus --format json \\
      | scripts/accuracy-tables.py ../shared/data ../shared/corpus

For each folder, one markdown table: every recording with a truth, its class, the filter
engine's (the default's) strides, final error %, RMS m, distance error % and footprints
found, the paper engine's final error and RMS, and the plain baseline of the folder's
README.md, with "worse" where the default does not beat it (final error; RMS for crawls,
whose path is too short for a percentage of it to mean much), as agent/tests/it/corpus.rs
counts them. Each recording's first run is used: the
magnetometer where it has one, as `eval` scores it. Standard library only.
"""

import json
import os
import sys

BY_RMS = ("motion capture crawl",)


def baselines(folder):
    """recording -> (final %, RMS m) from the README's tables (None where blank)."""
    out = {}
    header = None
    with open(os.path.join(folder, "README.md"), encoding="utf-8") as f:
        for line in f:
            cells = [c.strip() for c in line.strip().strip("|").split("|")]
            if len(cells) < 3:
                header = None
                continue
            if cells[0] == "recording":
                header = cells
                continue
            if header is None:
                continue

            def col(*names):
                return next((i for i, c in enumerate(header) if c in names), None)

            fin = col("baseline final %", "final error %")
            rms = col("baseline RMS m", "RMS error m")
            if fin is None or rms is None:
                continue

            def num(s):
                if s == "fails":
                    return float("inf")
                try:
                    return float(s)
                except ValueError:
                    return None

            f_, r_ = num(cells[fin]), num(cells[rms])
            if f_ is not None or r_ is not None:
                out[cells[0]] = (f_, r_)
    return out


def fmt(v, digits):
    return "" if v is None else f"{v:.{digits}f}"


def main():
    folders = sys.argv[1:]
    if not folders:
        sys.exit(__doc__)
    first = {}
    for line in sys.stdin:
        if not line.strip():
            continue
        r = json.loads(line)
        first.setdefault((r["recording"], r["engine"]), r)
    for folder in folders:
        base = baselines(folder)
        names = sorted(
            n[: -len(".json")]
            for n in os.listdir(folder)
            if n.endswith(".json") and os.path.exists(os.path.join(folder, n[: -len(".json")] + ".csv"))
        )
        print(f"`{folder}`:\n")
        print(
            "| recording | class | strides | final % | RMS m | distance % | footprints "
            "| paper: final % / RMS m | baseline: final % / RMS m |"
        )
        print("|---|---|---|---|---|---|---|---|---|")
        for name in names:
            ekf = first.get((name, "ekf"))
            paper = first.get((name, "paper"))
            if ekf is None or ekf.get("final_error_pct") is None:
                continue
            b = base.get(name)
            worse = ""
            if b is not None:
                mine, theirs = (
                    (ekf["rms_m"], b[1]) if ekf["class"] in BY_RMS else (ekf["final_error_pct"], b[0])
                )
                if theirs is not None and mine >= theirs:
                    worse = " worse"
            fp = (
                f"{ekf['truth_found']}/{ekf['truth_stances']}"
                if ekf.get("truth_found") is not None and ekf.get("distance_error_pct") is not None
                else ""
            )
            pp = (
                f"{fmt(paper.get('final_error_pct'), 3)} / {fmt(paper.get('rms_m'), 3)}"
                if paper
                else ""
            )
            bb = "" if b is None else f"{fmt(b[0], 3)} / {fmt(b[1], 3)}{worse}"
            print(
                f"| {name} | {ekf['class']} | {ekf['strides']} | {fmt(ekf['final_error_pct'], 3)} "
                f"| {fmt(ekf['rms_m'], 3)} | {fmt(ekf.get('distance_error_pct'), 2)} | {fp} | {pp} | {bb} |"
            )
        print()


if __name__ == "__main__":
    main()
