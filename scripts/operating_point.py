#!/usr/bin/python3
"""The operating point: detection rate against the threshold on the
false-alarm bound (`--max-false-alarms`), per use case and the real video.

For each NAME and threshold T, reads the image-level score that
scripts/score.py wrote of the detections at that threshold,
REPORTS/operating_point/NAME_T_score.json (T written as in the file name,
e.g. 1e-06), and prints a Markdown table (right and wrong identifications
per threshold) and writes REPORTS/operating_point.png (rate against
threshold, log x; needs Debian's python3-matplotlib, skipped with a note)
and REPORTS/operating_point.json.

Usage: operating_point.py REPORTS_DIR THRESHOLDS NAME [NAME ...]
  THRESHOLDS: comma-separated, e.g. 1e-02,1e-03,1e-04
Python 3 standard library (and matplotlib for the plot)."""
import json
import os
import sys


def main():
    if len(sys.argv) < 4:
        print(__doc__, file=sys.stderr)
        sys.exit(2)
    root = sys.argv[1]
    thresholds = sys.argv[2].split(",")
    names = sys.argv[3:]
    table = {}
    for name in names:
        row = {}
        for t in thresholds:
            path = os.path.join(root, "operating_point", f"{name}_{t}_score.json")
            if not os.path.exists(path):
                print(f"warning: {path}: not found; left out", file=sys.stderr)
                continue
            with open(path, encoding="utf-8") as f:
                s = json.load(f)
            row[t] = {
                "test_images": s["test_images"],
                "right": s["identified_right"],
                "wrong": s["identified_wrong"],
                "rate": s["full_pipeline_detection_rate"],
            }
        table[name] = row
    tmp = os.path.join(root, "operating_point.json.part")
    with open(tmp, "w", encoding="utf-8") as f:
        json.dump({"thresholds": [float(t) for t in thresholds], "rows": table}, f, indent=1)
    os.replace(tmp, os.path.join(root, "operating_point.json"))

    print("\n## Detection rate against the operating point (--max-false-alarms)\n")
    print("Each cell: right identifications / test frames (wrong ones in brackets), the whole pipeline "
          "run afresh at that threshold (scored by scripts/score.py).\n")
    print("| set | " + " | ".join(thresholds) + " |")
    print("|---|" + "---|" * len(thresholds))
    for name, row in table.items():
        cells = []
        for t in thresholds:
            c = row.get(t)
            cells.append("n/a" if c is None else
                         f"{100 * c['rate']:.1f}% ({c['wrong']})" if c["rate"] is not None else "n/a")
        print(f"| {name} | " + " | ".join(cells) + " |")
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("(no plot: python3-matplotlib is not installed)", file=sys.stderr)
        return
    fig, ax = plt.subplots(figsize=(6, 4), dpi=100)
    xs = [float(t) for t in thresholds]
    for name, row in table.items():
        pts = [(float(t), 100 * row[t]["rate"]) for t in thresholds if t in row and row[t]["rate"] is not None]
        if pts:
            ax.semilogx([p[0] for p in pts], [p[1] for p in pts], "o-", ms=4, label=name)
    ax.set_xlim(max(xs) * 2, min(xs) / 2)
    ax.set_xlabel("--max-false-alarms (threshold on the bound; stricter to the right)")
    ax.set_ylabel("frames identified right, %")
    ax.set_title("Detection rate against the operating point")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(os.path.join(root, "operating_point.part.png"))
    os.replace(os.path.join(root, "operating_point.part.png"), os.path.join(root, "operating_point.png"))


if __name__ == "__main__":
    main()
