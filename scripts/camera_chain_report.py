#!/usr/bin/env python3
"""The camera-chain table (issue 26): for each degraded copy of the real
video, the full-pipeline rate and the wrong answers of the clean-trained
model, the model trained with `--augment` on the clean frames, and the one
trained on that variant's own train frames.

Usage: camera_chain_report.py REPORTS NAME=CHAIN ... [--videos NAME|CHAIN|CODEC ...]
Reads REPORTS/camera_chain/<name>_<model>_evaluation/report.json (model:
clean, augment, matching), writes REPORTS/camera_chain.json and prints the
table (markdown).

With --videos, each variant is a copy recorded as a video (`itertag
degrade --video CODEC`), tracked by each model twice: from the video file
(<name>_<model>_video.jsonl) and from the copy's frames, which are the
video's decoded again (<name>_<model>_frames.jsonl, scored by score.py in
<name>_<model>_score.json). The two must give the same lines but for
`file` and `timing_ms`; the cell then shows the frames' score. Exit code 3
when any pair differs or is missing (the table says where); 1 on other
errors."""
import json
import os
import sys

MODELS = [("clean", "clean-trained"), ("augment", "--augment (clean frames)"),
          ("matching", "trained on the variant")]


def cell(report):
    if report is None:
        return None, "n/a"
    rate = report["full_pipeline_detection_rate"]
    wrong = round(report["wrong_identification_rate"] * report["test_images"])
    return {"rate": rate, "wrong": wrong, "test_images": report["test_images"]}, \
        f"{100 * rate:.1f}% ({wrong})"


def read_lines(path):
    with open(path, encoding="utf-8") as f:
        lines = [json.loads(line) for line in f if line.strip()]
    for line in lines:
        line.pop("file", None)
        line.pop("timing_ms", None)
    return lines


def video_cell(root, name, key):
    """The cell of a recorded video: the frames' score, or where the video's
    lines and its frames' lines part (a failure)."""
    base = os.path.join(root, "camera_chain", f"{name}_{key}")
    paths = [base + "_video.jsonl", base + "_frames.jsonl", base + "_score.json"]
    missing = [p for p in paths if not os.path.exists(p)]
    if missing:
        return {"same_as_frames": False, "detail": f"missing {missing[0]}"}, \
            f"**missing** `{os.path.basename(missing[0])}`", False
    video, frames = read_lines(paths[0]), read_lines(paths[1])
    differ = [k for k, (a, b) in enumerate(zip(video, frames)) if a != b]
    if len(video) != len(frames) or differ:
        text = f"video {len(video)} lines, frames {len(frames)}" + (
            f"; differ at frames {differ[:5]}" if differ else "")
        return {"same_as_frames": False, "detail": text}, f"**differs** ({text})", False
    with open(paths[2]) as f:
        score = json.load(f)
    value = {"rate": score["full_pipeline_detection_rate"],
             "wrong": score["identified_wrong"], "test_images": score["test_images"],
             "same_as_frames": True, "frames": len(video)}
    return value, f"{100 * value['rate']:.1f}% ({value['wrong']}), tracked", True


def main(root, variants, videos):
    rows, record, same = [], {}, True
    for entry in variants:
        name, chain = entry.split("=", 1)
        cells, texts = {}, []
        for key, _ in MODELS:
            path = os.path.join(root, "camera_chain", f"{name}_{key}_evaluation", "report.json")
            report = None
            if os.path.exists(path):
                with open(path) as f:
                    report = json.load(f)
            value, text = cell(report)
            cells[key] = value
            texts.append(text)
        record[name] = {"chain": chain, **cells}
        rows.append(f"| {name} | {f'`{chain}`' if chain else 'none'} | " + " | ".join(texts) + " |")
    for entry in videos:
        name, chain, codec = entry.split("|")
        cells, texts = {}, []
        for key, _ in MODELS:
            value, text, ok = video_cell(root, name, key)
            same = same and ok
            cells[key] = value
            texts.append(text)
        record[name] = {"chain": chain, "video": codec, **cells}
        rows.append(f"| {name} | `{chain}`, then a `{codec}` video | " + " | ".join(texts) + " |")
    with open(os.path.join(root, "camera_chain.json"), "w") as f:
        json.dump(record, f, indent=1, sort_keys=True)
    print("## Camera chains: the real video degraded (itertag degrade)\n")
    print("Each cell: full-pipeline detection rate on the variant's test frames "
          "(wrong identifications in brackets).\n")
    print("| variant | chain | " + " | ".join(title for _, title in MODELS) + " |")
    print("|---|---|" + "---|" * len(MODELS))
    print("\n".join(rows))
    if videos:
        print("\nA row with a video: the copy recorded as one video (`itertag degrade "
              "--video`), followed by `itertag track` from the video file; the rate is "
              "that of tracking the copy's frames (the video's, decoded again), which "
              + ("gave the same lines as the video in every cell." if same else
                 "**did not** give the same lines as the video everywhere (see the cells)."))
    return 0 if same else 3


if __name__ == "__main__":
    args = sys.argv[1:]
    videos = []
    if "--videos" in args:
        at = args.index("--videos")
        args, videos = args[:at], args[at + 1:]
        bad = [v for v in videos if v.count("|") != 2]
        if bad:
            sys.exit(f"camera_chain_report.py: --videos {bad[0]!r}: expected NAME|CHAIN|CODEC")
    if len(args) < 2:
        sys.exit("usage: camera_chain_report.py REPORTS NAME=CHAIN ... [--videos NAME|CHAIN|CODEC ...]")
    sys.exit(main(args[0], args[1:], videos))
