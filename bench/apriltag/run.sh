#!/usr/bin/env bash
# AprilTag side by side: renders frames with our camera benchmark (lab camera-bench --dump), runs
# the AprilRobotics reference detector (detect.c against Debian's libapriltag, tag36h11, up to 2
# corrected bits, the row's quad decimation, the library's other defaults, one thread) on exactly
# the frames our detector got, and prints one Markdown table: robot tags in view, found by ours,
# found by the reference with 0 and with up to 2 corrected bits, the reference's detections of ids
# not in view, and its median detect time per frame. Not run by CI.
#
#   bench/apriltag/run.sh [CAMERA-BENCH ARGS...]
#
# e.g. bench/apriltag/run.sh --resolutions 1280x720 --noise 6 --decimate 2,auto --jpeg 0,70
# (a row at `--decimate auto` is ours at camera_bridge capture's default against the
# reference at its default, 2).
# Uses target/release/lab as it is (build it first: cargo build --release -p lab). Writes
# target/apriltag/{detect,ours.md,frames/,reference/}; ours.md is camera-bench's own table.
# Needs libapriltag-dev (apriltag 3.x; installed with apt-get if its header is missing), gcc and
# python3. Everything heavy runs under nice -n 19.
set -euo pipefail
root="$(cd "$(dirname "$0")/../.." && pwd)"
cd "$root"
out="$root/target/apriltag"
mkdir -p "$out"

if [ ! -f /usr/include/apriltag/apriltag.h ]; then
  echo "apriltag: /usr/include/apriltag/apriltag.h missing, installing libapriltag-dev" >&2
  apt-get install -y libapriltag-dev
fi
if [ ! -x "$out/detect" ] || [ bench/apriltag/detect.c -nt "$out/detect" ]; then
  nice -n 19 gcc -O2 -I/usr/include/apriltag bench/apriltag/detect.c -o "$out/detect" -lapriltag
fi

rm -rf "$out/frames" "$out/reference"
mkdir -p "$out/reference"
nice -n 19 target/release/lab camera-bench --dump "$out/frames" "$@" > "$out/ours.md"

for dir in "$out"/frames/*/; do
  row="$(basename "$dir")"
  if [[ "$row" =~ -d([0-9]+)- ]]; then
    decimate="${BASH_REMATCH[1]}"
  elif [[ "$row" =~ -dauto- ]]; then
    # Ours picks its decimation from the tags (camera_bridge capture's default); the
    # reference runs at its own default, 2.
    decimate=2
  else
    echo "apriltag: no -dN- in row name $row" >&2
    exit 1
  fi
  nice -n 19 "$out/detect" --decimate "$decimate" --max-hamming 2 "$dir"*.pgm \
    > "$out/reference/$row.csv" 2> "$out/reference/$row.log"
  echo "apriltag: $row done ($(cat "$out/reference/$row.log"))" >&2
done
python3 bench/apriltag/summary.py "$out/frames" "$out/reference" "$out/ours.md"
