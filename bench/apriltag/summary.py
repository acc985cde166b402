"""The table of bench/apriltag/run.sh: per camera-bench row, the robot tags in view, how many our
capture path found (DIR/ROW/tags.csv) and how many the reference detector found (REF/ROW.csv from
detect, REF/ROW.log with its median time), exact reads and reads with up to 2 corrected bits, and
its detections of ids that were not in view.

    python3 summary.py FRAMES_DIR REFERENCE_DIR OURS_MD

A tag counts as found by the reference if its id is among that frame's detections. Floor tags
(100..105) are ignored; any other id that is not a robot tag in view in that frame is a false
detection. Below the table, notes list the rows where the two disagree on which tags were found
(tag by tag, not only in number). Rows come in the order of OURS_MD (camera-bench's own table),
whose "robots found" is also checked against tags.csv.
"""
import csv
import os
import re
import sys

ROBOT_TAGS = range(0, 4)
FLOOR_TAGS = range(100, 106)


def row_name(cells):
    """The --dump directory name of one row of camera-bench's Markdown table."""
    image, noise, dec, height, k1, tilt, jpeg, model = cells[:8]
    q = "0" if jpeg == "raw" else jpeg.lstrip("q")
    return f"{image}-n{noise}-d{dec}-h{height}-k{k1}-t{tilt}-q{q}-{model}"


def ours_rows(path):
    """(row name, robots found cell) in table order."""
    rows = []
    with open(path) as f:
        for line in f:
            cells = [c.strip() for c in line.strip().strip("|").split("|")]
            if len(cells) < 9 or cells[0] == "image" or set(cells[0]) <= set("-"):
                continue
            rows.append((row_name(cells), cells[8]))
    return rows


def frame_of(path):
    return int(os.path.splitext(os.path.basename(path))[0])


def summarise(frames_dir, ref_dir, row):
    in_view = {}  # frame -> set of robot tags in view
    ours_found = set()  # (frame, tag)
    with open(os.path.join(frames_dir, row, "tags.csv")) as f:
        for r in csv.DictReader(f):
            frame, tag = int(r["frame"]), int(r["tag"])
            if tag not in ROBOT_TAGS:
                continue
            in_view.setdefault(frame, set()).add(tag)
            if int(r["ours"]):
                ours_found.add((frame, tag))
    detections = {}  # frame -> {id: least hamming}
    copies = 0  # detections of an in-view id already detected in that frame
    with open(os.path.join(ref_dir, row + ".csv")) as f:
        for file, tag, hamming, _margin in csv.reader(f):
            frame, tag, hamming = frame_of(file), int(tag), int(hamming)
            seen = detections.setdefault(frame, {})
            if tag in seen and tag in in_view.get(frame, ()):
                copies += 1
            seen[tag] = min(hamming, seen.get(tag, hamming))
    exact = within = false = only_ref = only_ours = 0
    for frame, tags in in_view.items():
        seen = detections.get(frame, {})
        exact += sum(1 for t in tags if seen.get(t, 99) == 0)
        within += sum(1 for t in tags if t in seen)
        only_ref += sum(1 for t in tags if t in seen and (frame, t) not in ours_found)
        only_ours += sum(1 for t in tags if t not in seen and (frame, t) in ours_found)
    for frame, seen in detections.items():
        false += sum(1 for t in seen if t not in in_view.get(frame, ()) and t not in FLOOR_TAGS)
    with open(os.path.join(ref_dir, row + ".log")) as f:
        m = re.search(r"median_ms ([0-9.]+)", f.read())
    ms = m.group(1) if m else "?"
    total = sum(len(t) for t in in_view.values())
    return total, len(ours_found), exact, within, false, copies, only_ref, only_ours, ms


def main():
    frames_dir, ref_dir, ours_md = sys.argv[1:4]
    listed = ours_rows(ours_md)
    dirs = sorted(d for d in os.listdir(frames_dir) if os.path.isdir(os.path.join(frames_dir, d)))
    order = [name for name, _ in listed if name in dirs]
    order += [d for d in dirs if d not in order]
    found_cell = dict(listed)
    print("| row | robot tags in view | ours found | reference found (0 corrected bits) "
          "| reference found (≤ 2 bits) | reference detections of ids not in view (false) "
          "| reference median ms/frame |")
    print("|---|---|---|---|---|---|---|")
    notes = []
    for row in order:
        total, ours, exact, within, false, copies, only_ref, only_ours, ms = summarise(
            frames_dir, ref_dir, row)
        print(f"| {row} | {total} | {ours} | {exact} | {within} | {false} | {ms} |")
        if row in found_cell and found_cell[row] != f"{ours}/{total}":
            notes.append(f"{row}: camera-bench's table says {found_cell[row]}, tags.csv {ours}/{total}")
        if only_ref or only_ours:
            notes.append(f"{row}: the reference (≤ 2 bits) found {only_ref} robot tag(s) ours "
                         f"missed, ours {only_ours} it missed")
        if copies:
            notes.append(f"{row}: {copies} extra reference detection(s) of an id already found in the frame")
    for name, _ in listed:
        if name not in dirs:
            notes.append(f"{name}: in camera-bench's table but no frames were dumped")
    if notes:
        print()
        for n in notes:
            print(f"- {n}")


if __name__ == "__main__":
    main()
