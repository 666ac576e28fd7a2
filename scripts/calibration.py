#!/usr/bin/python3
"""Checks the false-alarm bound on null data: frames where no target can
be identified (target-free renders, another part's marks, real
photographs without a target).

A bound that deserves its name promises: over N null frames, the number of
frames whose best hypothesis has a bound <= t is at most about N * t (an
NFA is an expected number of false alarms per frame). For every threshold
t from 1e-1 to 1e-5 this script counts those frames and compares them with
N * t. Each frame's figure is `best_false_alarm_bound` of its detection
result (the smallest bound of any hypothesis that reached the acceptance
test, accepted or not); a frame with none counts as above every t.

Inputs are detection JSON Lines files (`itertag detect --out`, or
`itertag evaluate --detections`), given as NAME=FILE. Writes OUT.json (the
counts) and OUT.png (observed against promised, log-log; needs Debian's
python3-matplotlib, skipped with a note without it) and prints a table.
Exit status 0 whether or not the promise holds: the verdict is in the
output (`holds`: every count at most N t; `consistent`: every count has a
Poisson chance of at least 1e-3 if the promise held exactly), for the
report to state honestly.

Usage: calibration.py OUT NAME=FILE.jsonl [NAME=FILE.jsonl ...]"""
import json
import math
import os
import sys

THRESHOLDS = [10 ** (-k / 2) for k in range(2, 11)]  # 1e-1 ... 1e-5


def tail(observed, mean):
    """P(X >= observed) for X Poisson of the given mean: how surprising the
    count would be if the bound's promise held with equality."""
    if observed <= 0:
        return 1.0
    term = math.exp(-mean)
    below = term
    for k in range(1, observed):
        term *= mean / k
        below += term
    return max(0.0, 1.0 - below)


def read(path):
    bounds = []
    with open(path, encoding="utf-8") as f:
        for n, line in enumerate(f, 1):
            if not line.strip():
                continue
            try:
                r = json.loads(line)
            except ValueError as e:
                sys.exit(f"error: {path}:{n}: not JSON: {e}")
            if r.get("status") == "error":
                continue
            b = r.get("best_false_alarm_bound")
            bounds.append(math.inf if b is None else float(b))
    return bounds


def main():
    if len(sys.argv) < 3:
        sys.exit(__doc__)
    out = sys.argv[1]
    sets = {}
    for arg in sys.argv[2:]:
        name, sep, path = arg.partition("=")
        if not sep:
            sys.exit(f"error: {arg}: expected NAME=FILE.jsonl")
        if not os.path.isfile(path):
            print(f"warning: {path}: not found; {name} left out", file=sys.stderr)
            continue
        sets[name] = read(path)
    bounds = [b for v in sets.values() for b in v]
    n = len(bounds)
    rows = []
    for t in THRESHOLDS:
        observed = sum(b <= t for b in bounds)
        rows.append({"threshold": t, "observed": observed, "promised": n * t, "holds": observed <= n * t,
                     "chance_of_as_many": tail(observed, n * t)})
    finite = sorted(b for b in bounds if math.isfinite(b))
    report = {
        "frames": n,
        "sets": {k: len(v) for k, v in sets.items()},
        "frames_with_a_bound": len(finite),
        "smallest_bound": finite[0] if finite else None,
        "rows": rows,
        "holds": all(r["holds"] for r in rows),
        "consistent": all(r["chance_of_as_many"] >= 1e-3 for r in rows),
    }
    os.makedirs(os.path.dirname(out) or ".", exist_ok=True)
    with open(out + ".json.part", "w", encoding="utf-8") as f:
        json.dump(report, f, indent=1)
    os.replace(out + ".json.part", out + ".json")
    print(f"\n## False-alarm bound on null data ({n} frames: "
          + ", ".join(f"{k} {len(v)}" for k, v in sets.items()) + ")\n")
    print("| threshold t | null frames with bound <= t | promised (N t) | holds | chance of as many if the promise held exactly |")
    print("|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['threshold']:.0e} | {r['observed']} | {r['promised']:.1f} | {'yes' if r['holds'] else 'NO'} | "
              f"{r['chance_of_as_many']:.2g} |")
    smallest = f"{finite[0]:.2e}" if finite else "none"
    print(f"\n{len(finite)} of the {n} null frames had a hypothesis reach the acceptance test "
          "(the others count as above every threshold).")
    print(f"\nsmallest bound on any null frame: {smallest}; the promise "
          f"{'holds at every threshold' if report['holds'] else 'FAILS at some threshold'}"
          f"{'' if report['holds'] else (' (every count still has a chance of at least 1e-3 under it)' if report['consistent'] else ' (and some count is beyond chance under it)')}")
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("(no plot: python3-matplotlib is not installed)", file=sys.stderr)
        return
    fig, ax = plt.subplots(figsize=(5, 4), dpi=100)
    ts = [r["threshold"] for r in rows]
    ax.loglog(ts, [r["promised"] for r in rows], "k--", label="promised: N t")
    # Zero counts drawn at 0.5 so that they show on a log axis.
    ax.loglog(ts, [max(r["observed"], 0.5) for r in rows], "o-", label="observed (0 drawn at 0.5)")
    ax.set_xlabel("threshold t on the false-alarm bound")
    ax.set_ylabel("null frames with bound <= t")
    ax.set_title(f"Calibration on {n} null frames")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(out + ".part.png")
    os.replace(out + ".part.png", out + ".png")


if __name__ == "__main__":
    main()
