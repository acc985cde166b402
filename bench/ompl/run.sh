#!/usr/bin/env bash
# OMPL side by side: plans every scenario of a suite directory with OMPL's control planners
# (RRT, SST, KPIECE1, through ompl_bench.cpp and the planner's own checker) and with ours (the
# default connect search and the paper's RRT), the
# same seeds and time limit, one run at a time, and prints one table. Not run by CI.
#
#   bench/ompl/run.sh [SUITE_DIR] [SEEDS] [TIME_LIMIT_S]
#
# Without SUITE_DIR it writes one (planner suite --per-family 1 --scales 1,10 --models
# rotated-ellipse,crooked-egg) to target/ompl-suite. Needs Debian's libompl-dev (OMPL 1.5) and
# libeigen3-dev, g++ and python3: apt-get install libompl-dev g++ python3.
set -euo pipefail
root="$(cd "$(dirname "$0")/../.." && pwd)"
cd "$root"
suite="${1:-$root/target/ompl-suite}"
seeds="${2:-3}"
limit="${3:-30}"
out="$root/target/ompl-bench"
mkdir -p "$out"

cargo build --release --locked -p planner -p perimeter-ffi
if [ ! -d "$suite" ]; then
  target/release/planner suite --out "$suite" --per-family 1 --scales 1,10 \
    --models rotated-ellipse,crooked-egg
fi
g++ -O2 -std=c++17 -I/usr/include/ompl-1.5 -I/usr/include/eigen3 bench/ompl/ompl_bench.cpp \
  -o "$out/ompl_bench" -L"$root/target/release" -lperimeter_ffi -lompl \
  -Wl,-rpath,"$root/target/release"

echo "scenario,planner,seed,solved,time_s,tree_size,validity_checks,nearest_m" > "$out/ompl.csv"
for f in "$suite"/*.toml; do
  for planner in rrt sst kpiece; do
    for ((seed = 0; seed < seeds; seed++)); do
      "$out/ompl_bench" "$f" "$planner" "$seed" "$limit" >> "$out/ompl.csv"
    done
  done
  echo "ompl: $(basename "$f") done" >&2
done
# OMPL's time is to its first solution, and so is ours: --first skips the anytime improvement
# and the searches after it, which `planner bench` would leave out of the time anyway.
for algorithm in connect rrt; do
  target/release/planner bench --suite "$suite" --seeds "$seeds" --max-time "$limit" --first \
    --algorithm "$algorithm" --out "$out/ours-$algorithm.csv" > "$out/ours-$algorithm.md"
done
python3 bench/ompl/summary.py "$limit" "$out/ompl.csv" "$out/ours-connect.csv" "$out/ours-rrt.csv"
