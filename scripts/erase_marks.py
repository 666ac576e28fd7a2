#!/usr/bin/python3
"""Null data from a real labelled dataset: every visible mark erased.

For each image, each labelled visible mark is painted over with the median
grey of a ring around it (a disc of radius 0.75 d + 4 px, d the mark's
projected diameter from the labelled pose, bloom included), and the copy is
labelled with every mark hidden; the pose is kept (the part is still
there: a tracker's windows can be put where the marks were). What is
left is the real scene, its
clutter, camera and distractors (on the 4-dot video: the large white
disc, the hand, the posters), without a target: any identification there
is a false one. Deterministic.

Usage: erase_marks.py SRC_DATASET OUT_DATASET"""
import json
import math
import os
import shutil
import sys


def rodrigues(r):
    theta = math.sqrt(sum(v * v for v in r))
    if theta < 1e-12:
        return [[1, 0, 0], [0, 1, 0], [0, 0, 1]]
    k = [v / theta for v in r]
    c, s, v = math.cos(theta), math.sin(theta), 1 - math.cos(theta)
    kx, ky, kz = k
    return [
        [c + kx * kx * v, kx * ky * v - kz * s, kx * kz * v + ky * s],
        [ky * kx * v + kz * s, c + ky * ky * v, ky * kz * v - kx * s],
        [kz * kx * v - ky * s, kz * ky * v + kx * s, c + kz * kz * v],
    ]


def main():
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    try:
        from PIL import Image
    except ImportError:
        sys.exit(f"error: {sys.executable} has no Pillow: run scripts/setup and use /usr/bin/python3")
    src, out = sys.argv[1], sys.argv[2]
    labels_path = os.path.join(src, "labels.json")
    with open(labels_path, encoding="utf-8") as f:
        labels = json.load(f)
    with open(os.path.join(src, labels["constellation"]), encoding="utf-8") as f:
        config = json.load(f)
    fx, diameter = config["camera"]["fx"], config["marker"]["diameter_mm"]
    positions = {m["id"]: m["position_mm"] for m in config["markers"]}
    if os.path.exists(out):
        shutil.rmtree(out)
    os.makedirs(os.path.join(out, "images"))
    shutil.copy(os.path.join(src, labels["constellation"]), os.path.join(out, "constellation.json"))
    entries = []
    for entry in labels["images"]:
        image = Image.open(os.path.join(src, entry["file"])).convert("L")
        px = image.load()
        w, h = image.size
        pose = entry.get("pose")
        for m in entry["markers"]:
            if not m.get("visible") or m.get("x") is None:
                continue
            d = 20.0
            if pose:
                r = rodrigues(pose["rvec"])
                p = positions[m["id"]]
                z = sum(r[2][i] * p[i] for i in range(3)) + pose["tvec"][2]
                d = fx * diameter / max(z, 1e-6)
            radius = 0.75 * d + 4.0
            cx, cy = m["x"], m["y"]
            ring = [
                px[x, y]
                for y in range(max(0, int(cy - radius - 6)), min(h, int(cy + radius + 7)))
                for x in range(max(0, int(cx - radius - 6)), min(w, int(cx + radius + 7)))
                if radius + 2 <= math.hypot(x - cx, y - cy) <= radius + 5
            ]
            fill = sorted(ring)[len(ring) // 2] if ring else 0
            for y in range(max(0, int(cy - radius)), min(h, int(cy + radius + 2))):
                for x in range(max(0, int(cx - radius)), min(w, int(cx + radius + 2))):
                    if math.hypot(x - cx, y - cy) <= radius:
                        px[x, y] = fill
        name = os.path.join("images", os.path.basename(entry["file"]))
        image.save(os.path.join(out, name + ".part.png"), format="PNG")
        os.replace(os.path.join(out, name + ".part.png"), os.path.join(out, name))
        entries.append(
            {
                "file": name,
                "split": "test",
                "pose": entry.get("pose"),
                "markers": [{"id": m["id"], "x": None, "y": None, "visible": False} for m in entry["markers"]],
            }
        )
    labels = {"format": "itertag-dataset/1", "constellation": "constellation.json", "images": entries}
    with open(os.path.join(out, "labels.json.part"), "w", encoding="utf-8") as f:
        json.dump(labels, f, indent=1)
    os.replace(os.path.join(out, "labels.json.part"), os.path.join(out, "labels.json"))
    print(f"wrote {len(entries)} images with their marks erased to {out}")


if __name__ == "__main__":
    main()
