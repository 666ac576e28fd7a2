#!/usr/bin/python3
"""Builds a dataset of another part's marks for a model: the test images of
use case B labelled for constellation A with every mark hidden, so that
`itertag evaluate` counts any identification there as a wrong one.

Usage: scripts/foreign_marks.py A B   (writes datasets/A_sees_B/)
Run from the repository root, after datasets/B has been rendered."""
import json
import os
import shutil
import sys


def main() -> None:
    if len(sys.argv) != 3:
        sys.exit("usage: scripts/foreign_marks.py MODEL_USE_CASE IMAGES_DATASET")
    a, b = sys.argv[1], sys.argv[2]
    src = os.path.join("datasets", b)
    paths = [os.path.join(src, "labels.json"), os.path.join("configs", f"{a}.json")]
    for path in paths:
        if not os.path.isfile(path):
            sys.exit(f"{path}: not found (render datasets/{b} first; run from the repository root)")
    try:
        with open(paths[0], encoding="utf-8") as f:
            labels = json.load(f)
        with open(paths[1], encoding="utf-8") as f:
            config = json.load(f)
        ids = [m["id"] for m in config["markers"]]
        entries = [e for e in labels["images"] if e["split"] == "test"]
    except (ValueError, KeyError, TypeError) as e:
        sys.exit(f"{paths[0]} or {paths[1]}: not a dataset and a constellation config ({e!r})")
    images = [
        {
            "file": os.path.join("..", b, e["file"]),
            "markers": [{"id": i, "visible": False} for i in ids],
            "split": "test",
        }
        for e in entries
    ]
    out = os.path.join("datasets", f"{a}_sees_{b}")
    tmp = out + ".part"
    shutil.rmtree(tmp, ignore_errors=True)
    os.makedirs(tmp)
    shutil.copy(os.path.join("configs", f"{a}.json"), os.path.join(tmp, "constellation.json"))
    with open(os.path.join(tmp, "labels.json"), "w", encoding="utf-8") as f:
        json.dump(
            {"format": labels["format"], "constellation": "constellation.json", "images": images},
            f,
            indent=1,
        )
    shutil.rmtree(out, ignore_errors=True)
    os.rename(tmp, out)
    print(f"{out}: {len(images)} test images of {b} labelled for {a}, every mark hidden")


if __name__ == "__main__":
    main()
