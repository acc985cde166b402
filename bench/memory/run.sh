#!/usr/bin/env bash
# lab's memory over a long simulated patrol: runs `lab run --patrol SECONDS` on the default
# scenario and samples the resident memory (VmRSS) of `lab` and of every pipeline process every
# INTERVAL seconds. Prints the samples as they come (also into OUT/memory.csv) and, at the end,
# lab's RSS after the first minute, its largest, its last and its growth per minute over the
# rest of the run, beside the recording's size. Extra arguments go to `lab run` (e.g.
# --view-rate 2).
#
#   bench/memory/run.sh [SECONDS [INTERVAL]] [-- LAB RUN ARGS...]
#
# Default: one hour of patrolling, a sample every 30 s.
set -euo pipefail
cd "$(dirname "$0")/../.."

patrol=${1:-3600}
interval=${2:-30}
shift $(( $# > 2 ? 2 : $# ))
[[ "${1:-}" == "--" ]] && shift
out=${OUT:-target/memory-bench}
mkdir -p "$out"

cargo build --release --locked -p lab -p camera_bridge -p planner -p tracker -p robot_driver -p sim >/dev/null
./target/release/lab run --patrol "$patrol" --out "$out/run" "$@" >"$out/lab.log" 2>&1 &
lab=$!

rss() { awk '/^VmRSS:/ {print $2}' "/proc/$1/status" 2>/dev/null || echo 0; }
echo "seconds,lab_kib,pipeline_kib,recording_bytes" >"$out/memory.csv"
printf '%8s %10s %14s %12s\n' seconds "lab MiB" "pipeline MiB" "run.mcap MiB"
start=$(date +%s)
while kill -0 "$lab" 2>/dev/null; do
  t=$(( $(date +%s) - start ))
  mine=$(rss "$lab")
  others=0
  for p in $(pgrep -P "$lab" || true); do others=$(( others + $(rss "$p") )); done
  bytes=$(stat -c %s "$out/run/run.mcap" 2>/dev/null || echo 0)
  echo "$t,$mine,$others,$bytes" >>"$out/memory.csv"
  awk -v t="$t" -v a="$mine" -v b="$others" -v c="$bytes" \
    'BEGIN { printf "%8d %10.1f %14.1f %12.1f\n", t, a/1024, b/1024, c/1048576 }'
  sleep "$interval"
done
wait "$lab" && verdict=passed || verdict="failed (exit $?)"
awk -F, 'NR > 1 && $2 > 0 { t[n] = $1; r[n] = $2; m[n] = $4; n++ }
  END {
    if (n < 3) { print "too few samples"; exit 1 }
    for (i = 0; i < n && t[i] < 60; i++) {}
    if (i >= n - 1) i = 0
    max = 0; for (j = 0; j < n; j++) if (r[j] > max) max = r[j]
    minutes = (t[n-1] - t[i]) / 60
    printf "lab RSS: %.1f MiB after %d s, largest %.1f MiB, last %.1f MiB: %+.3f MiB a minute over %.1f minutes\n",
      r[i]/1024, t[i], max/1024, r[n-1]/1024, (r[n-1]-r[i])/1024/minutes, minutes
    printf "recording: %.1f MiB, %.1f MiB a minute\n", m[n-1]/1048576, (m[n-1]-m[i])/1048576/minutes
  }' "$out/memory.csv"
echo "lab run: $verdict ($(grep -o 'verdict: [a-z]*' "$out/lab.log" | tail -1)); log in $out/lab.log"
