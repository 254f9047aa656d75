#!/usr/bin/env python3
"""Compares two `whiskerd replay --csv` outputs of the same recording (e.g. the x86-64 and
the aarch64 build): the same rows, times and health flags exactly, every estimate column
within |a - b| <= ABS + REL * max(|a|, |b|).

usage: compare_replay.py A.csv B.csv [--abs 1e-9] [--rel 1e-9]

Prints the largest difference per quantity (mean and variance columns of v_wind_w, f_drag_w,
...) and overall, and how many values are bit-identical; exits 1 past the tolerance.
"""

import argparse
import csv
import math
import sys

EXACT = {"time_us", "health", "airflow_source"}


def read(path):
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    if not rows:
        sys.exit(f"{path}: empty")
    return rows[0], rows[1:]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("a")
    ap.add_argument("b")
    ap.add_argument("--abs", type=float, default=1e-9, dest="abs_tol")
    ap.add_argument("--rel", type=float, default=1e-9, dest="rel_tol")
    args = ap.parse_args()
    ha, ra = read(args.a)
    hb, rb = read(args.b)
    if ha != hb:
        sys.exit(f"different columns:\n{ha}\n{hb}")
    if len(ra) != len(rb):
        sys.exit(f"different row counts: {len(ra)} vs {len(rb)}")
    if not ra:
        sys.exit("no estimates to compare")
    worst = {}  # quantity -> (abs diff, column, row)
    identical = total = 0
    failures = []
    for i, (x, y) in enumerate(zip(ra, rb)):
        for col, u, v in zip(ha, x, y):
            if col in EXACT:
                if u != v:
                    failures.append(f"row {i} {col}: {u} vs {v}")
                continue
            if col.startswith("truth_"):
                continue  # the recording's truth, not an estimate
            total += 1
            if u == v:
                identical += 1
                d = 0.0
            elif u == "" or v == "":
                failures.append(f"row {i} {col}: '{u}' vs '{v}'")
                continue
            else:
                fu, fv = float(u), float(v)
                if math.isnan(fu) and math.isnan(fv):
                    identical += 1
                    continue
                d = abs(fu - fv)
                if not d <= args.abs_tol + args.rel_tol * max(abs(fu), abs(fv)):
                    failures.append(f"row {i} {col}: {u} vs {v} (diff {d:.3g})")
            q = col.rsplit("_", 1)[0] if col.endswith(("_var", "_sigma")) else col
            q = q.rsplit("_", 1)[0] if q.startswith(("v_", "f_")) else q
            kind = "variance" if col.endswith(("_var", "_sigma")) else "mean"
            key = f"{q} ({kind})"
            if d >= worst.get(key, (-1.0,))[0]:
                worst[key] = (d, col, i)
    print(f"{len(ra)} estimates, {total} values: {identical} bit-identical")
    for key, (d, col, i) in sorted(worst.items()):
        print(f"  {key:28s} largest |diff| {d:.3g} ({col}, row {i})")
    overall = max(worst.values())
    print(f"largest difference: {overall[0]:.3g} ({overall[1]}, row {overall[2]}); "
          f"tolerance {args.abs_tol:g} + {args.rel_tol:g} |x|")
    if failures:
        print(f"{len(failures)} values out of tolerance, first ones:", file=sys.stderr)
        for f in failures[:10]:
            print("  " + f, file=sys.stderr)
        sys.exit(1)


if __name__ == "__main__":
    main()
