#!/usr/bin/env python3
"""The camera-chain table (issue 26): for each degraded copy of the real
video, the full-pipeline rate and the wrong answers of the clean-trained
model, the model trained with `--augment` on the clean frames, and the one
trained on that variant's own train frames.

Usage: camera_chain_report.py REPORTS NAME=CHAIN ...
Reads REPORTS/camera_chain/<name>_<model>_evaluation/report.json (model:
clean, augment, matching), writes REPORTS/camera_chain.json and prints the
table (markdown)."""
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


def main(root, variants):
    rows, record = [], {}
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
    with open(os.path.join(root, "camera_chain.json"), "w") as f:
        json.dump(record, f, indent=1, sort_keys=True)
    print("## Camera chains: the real video degraded (itertag degrade)\n")
    print("Each cell: full-pipeline detection rate on the variant's test frames "
          "(wrong identifications in brackets).\n")
    print("| variant | chain | " + " | ".join(title for _, title in MODELS) + " |")
    print("|---|---|" + "---|" * len(MODELS))
    print("\n".join(rows))


if __name__ == "__main__":
    if len(sys.argv) < 3:
        sys.exit("usage: camera_chain_report.py REPORTS NAME=CHAIN ...")
    main(sys.argv[1], sys.argv[2:])
