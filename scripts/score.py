#!/usr/bin/python3
"""An independent scorer, written from the data contract alone
(the project's binding data contract, described for users in
docs/formats.md: "Dataset", "Detection result" and "Scoring"), not from the Rust code, so that the numbers
`itertag evaluate` reports can be checked by a second implementation.

Reads a dataset's labels.json (and the constellation config it names) and
a detection JSON Lines file (one detection result per image, as written by
`itertag detect --out` or `itertag evaluate --detections`; `file` must be
the image's path as labels.json gives it), and prints the image-level
figures of the Scoring section as JSON:

  test_images, identified_right, identified_wrong, rejected,
  full_pipeline_detection_rate, wrong_identification_rate, rejection_rate,
  identifiable_images, full_pipeline_detection_rate_identifiable,
  identified_with_too_few_marks (files), error_images (files),
  reported_markers {right, excused, wrong}, centre_error_px {mean, max}.

A test image without a detection line counts as status "error" (it is in
every denominator, as the contract asks of images that fail to decode).

Usage: score.py --dataset DIR --detections FILE.jsonl [--tolerance PX] [--out FILE.json]

Python 3 standard library only. Exit code 0 on success, 1 on a bad input.
"""
import argparse
import json
import math
import os
import sys

# Data contract, "Dataset": smallest match tolerance, and the tolerance when
# the pose (hence the projected size) is unknown, pixels.
MIN_TOLERANCE_PX = 2.0
UNKNOWN_POSE_TOLERANCE_PX = 3.0
# Scoring: an identified image needs this many right markers.
MIN_RIGHT = 4


class BadInput(Exception):
    pass


def rodrigues(rvec):
    """Rotation matrix (rows) of a Rodrigues vector, radians."""
    theta = math.sqrt(sum(v * v for v in rvec))
    if theta < 1e-15:
        return [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
    kx, ky, kz = (v / theta for v in rvec)
    c, s, v = math.cos(theta), math.sin(theta), 1.0 - math.cos(theta)
    return [
        [c + kx * kx * v, kx * ky * v - kz * s, kx * kz * v + ky * s],
        [ky * kx * v + kz * s, c + ky * ky * v, ky * kz * v - kx * s],
        [kz * kx * v - ky * s, kz * ky * v + kx * s, c + kz * kz * v],
    ]


def load_json(path):
    try:
        with open(path) as f:
            return json.load(f)
    except (OSError, ValueError) as e:
        raise BadInput(f"{path}: {e}")


def load_dataset(folder):
    labels_path = folder if folder.endswith(".json") else os.path.join(folder, "labels.json")
    root = os.path.dirname(labels_path)
    labels = load_json(labels_path)
    if labels.get("format") != "itertag-dataset/1":
        raise BadInput(f"{labels_path}: field `format`: expected \"itertag-dataset/1\"")
    constellation = load_json(os.path.join(root, labels["constellation"]))
    return labels, constellation


def tolerance(image, marker_id, constellation, override):
    """Match tolerance of one mark: max(2, 0.5 d), d = fx * diameter / z_cam
    with a known pose, else 3 px; or the user's override."""
    if override is not None:
        return override
    pose = image.get("pose")
    if pose is None:
        return UNKNOWN_POSE_TOLERANCE_PX
    position = next(m["position_mm"] for m in constellation["markers"] if m["id"] == marker_id)
    r = rodrigues(pose["rvec"])
    z = sum(r[2][k] * position[k] for k in range(3)) + pose["tvec"][2]
    if not z > 0.0:
        # Not covered by the contract (a mark behind the camera is never
        # visible); treated as an unknown size.
        return UNKNOWN_POSE_TOLERANCE_PX
    d = constellation["camera"]["fx"] * constellation["marker"]["diameter_mm"] / z
    return max(MIN_TOLERANCE_PX, 0.5 * d)


def judge_marker(image, reported, constellation, override):
    """'right', 'excused' or 'wrong' (Scoring, first paragraph)."""
    label = next((m for m in image["markers"] if m["id"] == reported["id"]), None)
    if label is None:
        return "wrong", None
    visible = bool(label["visible"])
    # `difficult` is only meaningful on a visible mark.
    difficult = visible and bool(label.get("difficult", False))
    matches = False
    distance = None
    if label.get("x") is not None and label.get("y") is not None:
        distance = math.hypot(reported["x"] - label["x"], reported["y"] - label["y"])
        matches = distance <= tolerance(image, label["id"], constellation, override)
    if visible and matches:
        return "right", distance
    if difficult or (not visible and matches):
        return "excused", None
    return "wrong", None


def score(labels, constellation, detections, override=None):
    by_file = {}
    for d in detections:
        by_file[d["file"]] = d
    test = [
        im
        for im in labels["images"]
        if im.get("split", "test") == "test" and im.get("labelled", True)
    ]
    right = wrong = rejected = identifiable = 0
    too_few, errors = [], []
    tally = {"right": 0, "excused": 0, "wrong": 0}
    centre_errors = []
    for im in test:
        required = [m for m in im["markers"] if m["visible"] and not m.get("difficult", False)]
        if len(required) >= MIN_RIGHT:
            identifiable += 1
        d = by_file.get(im["file"])
        status = d["status"] if d is not None else "error"
        if status == "error":
            errors.append(im["file"])
            continue
        if status in ("rejected", "not_found"):
            rejected += 1
            continue
        if status != "identified":
            raise BadInput(f"{im['file']}: field `status`: unexpected {status!r}")
        right_ids, n_wrong = set(), 0
        for m in d["markers"]:
            verdict, distance = judge_marker(im, m, constellation, override)
            tally[verdict] += 1
            if verdict == "right":
                right_ids.add(m["id"])
                centre_errors.append(distance)
            elif verdict == "wrong":
                n_wrong += 1
        if n_wrong > 0:
            wrong += 1
        elif len(right_ids) >= MIN_RIGHT:
            right += 1
        else:
            too_few.append(im["file"])
    n = len(test)

    def rate(num, den):
        return num / den if den else None

    return {
        "test_images": n,
        "identified_right": right,
        "identified_wrong": wrong,
        "rejected": rejected,
        "full_pipeline_detection_rate": rate(right, n),
        "wrong_identification_rate": rate(wrong, n),
        "rejection_rate": rate(rejected, n),
        "identifiable_images": identifiable,
        "full_pipeline_detection_rate_identifiable": rate(right, identifiable),
        "identified_with_too_few_marks": too_few,
        "error_images": errors,
        "reported_markers": tally,
        "centre_error_px": {
            "mean": sum(centre_errors) / len(centre_errors) if centre_errors else None,
            "max": max(centre_errors) if centre_errors else None,
        },
    }


def main(argv):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--dataset", required=True, help="dataset folder (labels.json)")
    p.add_argument("--detections", required=True, help="detection results, JSON Lines")
    p.add_argument("--tolerance", type=float, help="match tolerance override, pixels")
    p.add_argument("--out", help="also write the figures here (JSON)")
    args = p.parse_args(argv)
    try:
        labels, constellation = load_dataset(args.dataset)
        detections = []
        with open(args.detections) as f:
            for k, line in enumerate(f, 1):
                if line.strip():
                    try:
                        detections.append(json.loads(line))
                    except ValueError as e:
                        raise BadInput(f"{args.detections}: line {k}: {e}")
        result = score(labels, constellation, detections, args.tolerance)
    except (BadInput, OSError, KeyError, TypeError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    text = json.dumps(result, indent=2)
    print(text)
    if args.out:
        tmp = args.out + ".partial"
        with open(tmp, "w") as f:
            f.write(text + "\n")
        os.replace(tmp, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
