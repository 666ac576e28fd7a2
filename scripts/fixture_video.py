#!/usr/bin/python3
"""Cuts the committed handful of the real 4-dot video
(tests/fixtures/four_dots_video) out of its development set: 8 train and 8
test frames, labels and constellation unchanged.

Usage: scripts/fixture_video.py SRC_DATASET OUT_DIR"""
import json
import os
import shutil
import sys

TRAIN = [1, 33, 65, 97, 129, 161, 193, 225]
TEST = [6, 38, 70, 102, 134, 166, 198, 230]


def main():
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    src, out = sys.argv[1], sys.argv[2]
    with open(os.path.join(src, "labels.json"), encoding="utf-8") as f:
        labels = json.load(f)
    keep = []
    for entry in labels["images"]:
        n = int(entry["file"].split(".")[-2])
        if n in TRAIN or n in TEST:
            if (entry.get("split") == "train") != (n in TRAIN):
                sys.exit(f"{src}/labels.json: {entry['file']}: unexpected split {entry.get('split')}")
            keep.append(entry)
            os.makedirs(os.path.dirname(os.path.join(out, entry["file"])), exist_ok=True)
            shutil.copy(os.path.join(src, entry["file"]), os.path.join(out, entry["file"]))
    labels["images"] = keep
    with open(os.path.join(out, "labels.json"), "w", encoding="utf-8") as f:
        json.dump(labels, f, indent=1)
    shutil.copy(os.path.join(src, labels["constellation"]), os.path.join(out, "constellation.json"))
    print(f"wrote {len(keep)} frames to {out}")


if __name__ == "__main__":
    main()
