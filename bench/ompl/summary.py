"""One table from bench/ompl/run.sh's CSV files (ompl_bench's, then `planner bench --out`'s): success rate and time quantiles per family,
shape and planner, with unsolved runs censored at the time limit and quantiles interpolated
linearly between order statistics (numpy's default), as `planner bench` prints them."""

import csv
import os
import sys
from collections import defaultdict

FAMILIES = ("gaps", "maze", "clutter", "long", "hairpin")
MODELS = ("rotated-ellipse", "crooked-egg", "constant-area-ellipse", "ellipse")


def group(path):
    stem = os.path.basename(path).rsplit(".", 1)[0]
    family, _, rest = stem.partition("-")
    if family not in FAMILIES:
        return "fixed"
    return f"{family} / {next((m for m in MODELS if rest.startswith(m)), '')}"


def quantile(values, p):
    v = sorted(values)
    x = p * (len(v) - 1)
    i = int(x)
    return v[i] + (x - i) * (v[min(i + 1, len(v) - 1)] - v[i])


def main(limit, ompl_csv, *ours_csvs):
    runs = defaultdict(list)
    with open(ompl_csv) as f:
        for r in csv.DictReader(f):
            runs[(group(r["scenario"]), "OMPL " + r["planner"].upper())].append(
                (r["solved"] == "true", float(r["time_s"])))
    for path in ours_csvs:
        with open(path) as f:
            for r in csv.DictReader(f):
                runs[(r["group"], "ours (" + r["config"] + ")")].append(
                    (r["solved"] == "true", float(r["time_s"])))
    print("| group | planner | success | time p50 (s) | time p90 (s) |")
    print("|---|---|---|---|---|")
    for (g, planner) in sorted(runs):
        rs = runs[(g, planner)]
        times = [t if ok else limit for ok, t in rs]
        solved = sum(ok for ok, _ in rs)
        p50, p90 = quantile(times, 0.5), quantile(times, 0.9)
        fmt = lambda t: ("≥ " if t >= limit else "") + f"{t:.2f}"
        print(f"| {g} | {planner} | {solved}/{len(rs)} | {fmt(p50)} | {fmt(p90)} |")


if __name__ == "__main__":
    main(float(sys.argv[1]), sys.argv[2], *sys.argv[3:])
