#!/usr/bin/python3
"""The tracking table: each sequence tracked (`itertag track`) and detected
frame by frame (`itertag track --full`), side by side.

For each NAME=DATASET given, reads reports/NAME_tracked.jsonl and
reports/NAME_tracked_full.jsonl (one detection result per frame, `file` as
in the dataset's labels.json) and the image-level scores scripts/score.py
wrote of them (reports/NAME_tracked_score.json and
reports/NAME_tracked_full_score.json; test frames only), and prints a
Markdown table: right and wrong identifications of each, how many frames
the tracker found in its windows (`"method": "tracked"`), and times with
decoding excluded: the median frame of each run, and over the frames the
tracker found in its windows, the median and 95th percentile of their time
over the same frame's full detection in the other run (ratios within one
run of this script's inputs; percentiles interpolated linearly, NumPy's
default).

Usage: tracking_report.py REPORTS_DIR NAME=DATASET [NAME=DATASET ...]
Python 3 standard library only."""
import json
import os
import sys


def percentile(values, q):
    if not values:
        return None
    v = sorted(values)
    x = (len(v) - 1) * q
    i = int(x)
    if i + 1 >= len(v):
        return v[-1]
    return v[i] + (v[i + 1] - v[i]) * (x - i)


def read_lines(path):
    with open(path, encoding="utf-8") as f:
        return [json.loads(line) for line in f if line.strip()]


def frame_ms(r):
    t = r.get("timing_ms", {})
    return t.get("total", 0.0) - t.get("decode", 0.0)


def fmt(v, spec):
    return "n/a" if v is None else format(v, spec)


def main(argv):
    if len(argv) < 3:
        sys.exit(__doc__)
    reports = argv[1]
    rows = []
    for arg in argv[2:]:
        name, _, dataset = arg.partition("=")
        tracked = read_lines(os.path.join(reports, f"{name}_tracked.jsonl"))
        full = read_lines(os.path.join(reports, f"{name}_tracked_full.jsonl"))
        with open(os.path.join(reports, f"{name}_tracked_score.json"), encoding="utf-8") as f:
            ts = json.load(f)
        with open(os.path.join(reports, f"{name}_tracked_full_score.json"), encoding="utf-8") as f:
            fs = json.load(f)
        by_file = {r["file"]: r for r in full}
        in_windows = [r for r in tracked if r.get("method") == "tracked"]
        ratios = [
            frame_ms(r) / frame_ms(by_file[r["file"]])
            for r in in_windows
            if r["file"] in by_file and frame_ms(by_file[r["file"]]) > 0
        ]
        rows.append(
            "| {} | {} ({}) | {} / {} | {} / {} | {} of {} | {} ms | {} ms | {} / {} |".format(
                name,
                len(tracked),
                ts["test_images"],
                fs["identified_right"],
                fs["identified_wrong"],
                ts["identified_right"],
                ts["identified_wrong"],
                len(in_windows),
                len(tracked),
                fmt(percentile([frame_ms(r) for r in full], 0.5), ".2f"),
                fmt(percentile([frame_ms(r) for r in tracked], 0.5), ".2f"),
                fmt(percentile(ratios, 0.5), ".3f"),
                fmt(percentile(ratios, 0.95), ".3f"),
            )
        )
    print("## Tracking: each sequence tracked and detected frame by frame\n")
    print(
        "Right / wrong: identified test frames by the contract's scoring "
        "(scripts/score.py). Tracked: frames identified in the windows the "
        "last frames' poses gave (the rest were detected in full). Times: "
        "decoding excluded; the last column is a tracked frame's time over "
        "the same frame's full detection (median / 95th percentile).\n"
    )
    print(
        "| sequence | frames (test) | full detection: right / wrong | tracking: right / wrong "
        "| frames tracked | median frame, full | median frame, tracking "
        "| tracked frame / full detection |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for row in rows:
        print(row)


if __name__ == "__main__":
    main(sys.argv)
