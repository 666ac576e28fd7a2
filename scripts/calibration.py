#!/usr/bin/python3
"""Checks the false-alarm bound on null data, set by set: frames where no
target can be identified (target-free renders, impostor scenes, another
part's marks, real photographs without a target).

A bound that deserves its name promises: over N null frames, the number of
frames whose best hypothesis has a bound <= t is at most about N * t (an
NFA is an expected number of false alarms per frame). Each frame's figure
is `best_false_alarm_bound` of its detection result (the smallest bound of
any hypothesis that reached the acceptance test, accepted or not); a frame
with none counts as above every t.

The promise is checked for each set on its own (a pooled count hides a
hard set under easy ones), at every threshold t from 1e-1 to 1e-8 where
N * t >= 5 (below that a count of 0 is what any bound would give: no
power). A set *breaks* the promise at t when it has more than N * t such
frames and the Poisson chance of as many, were the promise exact, is below
1e-3. For each set the table also says how many frames had a hypothesis
reach the acceptance test at all, how many had one with a bound <= 1 (at
least as good as one chance agreement per frame), and the distribution
(quantiles) of the best bounds. A set where fewer than MIN_POWER frames
reach a bound <= 1 is marked "no power": it is reported, not counted as
evidence that the bound holds.

Inputs are detection JSON Lines files (`itertag detect --out`,
`itertag evaluate --detections`, `itertag track --null-priors`), given as
NAME=FILE. Writes OUT.json (per-set counts and verdicts) and OUT.png
(observed against promised per set, log-log; needs Debian's
python3-matplotlib, skipped with a note without it) and prints Markdown
tables. Exit status: 0 when no set breaks the promise, 1 when one does
(the sets are named), 2 on bad input.

Usage: calibration.py OUT NAME=FILE.jsonl [NAME=FILE.jsonl ...]"""
import json
import math
import os
import sys

THRESHOLDS = [10 ** (-k / 2) for k in range(2, 17)]  # 1e-1 ... 1e-8
# Below this many expected frames a threshold is not checked (no power).
MIN_EXPECTED = 5.0
# Poisson chance below which a count breaks the promise.
BREAK_CHANCE = 1e-3
# Frames with a bound <= 1 a set needs to count as evidence.
MIN_POWER = 20


def tail(observed, mean):
    """P(X >= observed) for X Poisson of the given mean: how surprising the
    count would be if the bound's promise held with equality."""
    if observed <= 0:
        return 1.0
    if mean <= 0:
        return 0.0
    # Summed in log space: means run to the thousands.
    log_term = -mean
    below = math.exp(log_term)
    for k in range(1, observed):
        log_term += math.log(mean / k)
        below += math.exp(log_term)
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
            if not isinstance(r, dict) or "status" not in r:
                sys.exit(f"error: {path}:{n}: not a detection result (no `status`)")
            if r.get("status") == "error":
                continue
            b = r.get("best_false_alarm_bound")
            if b is not None and not isinstance(b, (int, float)):
                sys.exit(f"error: {path}:{n}: `best_false_alarm_bound`: expected a number or null, got {b!r}")
            bounds.append(math.inf if b is None else float(b))
    return bounds


def quantile(sorted_values, q):
    """Linear interpolation between order statistics (NumPy's default)."""
    if not sorted_values:
        return None
    pos = q * (len(sorted_values) - 1)
    lo = math.floor(pos)
    hi = min(lo + 1, len(sorted_values) - 1)
    a, b = sorted_values[lo], sorted_values[hi]
    if math.isinf(a) or math.isinf(b):
        return a if pos == lo else math.inf
    return a + (b - a) * (pos - lo)


def check(bounds):
    n = len(bounds)
    rows = []
    for t in THRESHOLDS:
        observed = sum(b <= t for b in bounds)
        promised = n * t
        chance = tail(observed, promised)
        rows.append({
            "threshold": t, "observed": observed, "promised": promised,
            "checked": promised >= MIN_EXPECTED,
            "holds": observed <= promised,
            "chance_of_as_many": chance,
            "breaks": promised >= MIN_EXPECTED and observed > promised and chance < BREAK_CHANCE,
        })
    finite = sorted(b for b in bounds if math.isfinite(b))
    everything = sorted(bounds)
    at_most_one = sum(b <= 1.0 for b in finite)
    return {
        "frames": n,
        "reached_test": len(finite),
        "bound_at_most_1": at_most_one,
        "bound_at_most_0.1": sum(b <= 0.1 for b in finite),
        "power": at_most_one >= MIN_POWER,
        "smallest_bound": finite[0] if finite else None,
        # Over every frame (a frame with no hypothesis counts as infinite).
        "quantiles": {f"{q:g}": quantile(everything, q) for q in (0.001, 0.01, 0.1, 0.5)},
        # Over the frames that reached the test.
        "reached_quantiles": {f"{q:g}": quantile(finite, q) for q in (0.01, 0.1, 0.5, 0.9)},
        "rows": rows,
        "checked_thresholds": sum(r["checked"] for r in rows),
        "breaks": [r["threshold"] for r in rows if r["breaks"]],
        "holds": all(r["holds"] for r in rows if r["checked"]),
    }


def fmt(v):
    if v is None:
        return "n/a"
    if math.isinf(v):
        return "none"
    return f"{v:.1e}"


def main():
    if len(sys.argv) < 3:
        print(__doc__, file=sys.stderr)
        sys.exit(2)
    out = sys.argv[1]
    sets = {}
    for arg in sys.argv[2:]:
        name, sep, path = arg.partition("=")
        if not sep or not name:
            print(f"error: {arg}: expected NAME=FILE.jsonl", file=sys.stderr)
            sys.exit(2)
        if not os.path.isfile(path):
            print(f"warning: {path}: not found; {name} left out", file=sys.stderr)
            continue
        sets[name] = read(path)
    results = {name: check(bounds) for name, bounds in sets.items()}
    pooled = check([b for v in sets.values() for b in v])
    broken = [name for name, r in results.items() if r["breaks"]]
    report = {
        "thresholds": THRESHOLDS,
        "min_expected": MIN_EXPECTED,
        "break_chance": BREAK_CHANCE,
        "min_power": MIN_POWER,
        "sets": results,
        "pooled": pooled,
        "broken": broken,
        "holds": not broken,
    }
    os.makedirs(os.path.dirname(out) or ".", exist_ok=True)
    with open(out + ".json.part", "w", encoding="utf-8") as f:
        json.dump(report, f, indent=1)
    os.replace(out + ".json.part", out + ".json")

    n = pooled["frames"]
    print(f"\n## False-alarm bound on null data, set by set ({n} frames in {len(sets)} sets)\n")
    print("A set's promise: at most N t frames with a best bound <= t. Checked at every t with N t >= "
          f"{MIN_EXPECTED:g}; broken when the count exceeds N t with a Poisson chance below {BREAK_CHANCE:g}. "
          f"'Power': frames whose best hypothesis had a bound <= 1 (a set with fewer than {MIN_POWER} is no "
          "evidence either way).\n")
    print("| set | frames | reached the test | bound <= 1 | bound <= 0.1 | power | smallest bound | "
          "median bound (reached) | thresholds checked | worst count / N t (chance) | verdict |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for name, r in results.items():
        checked = [x for x in r["rows"] if x["checked"]]
        worst = min(checked, key=lambda x: x["chance_of_as_many"]) if checked else None
        worst_cell = (f"{worst['observed']} / {worst['promised']:.1f} at {worst['threshold']:.0e} "
                      f"({worst['chance_of_as_many']:.2g})") if worst else "n/a"
        verdict = ("BROKEN at " + ", ".join(f"{t:.0e}" for t in r["breaks"])) if r["breaks"] else (
            "holds" if r["holds"] else "over N t, within chance")
        print(f"| {name} | {r['frames']} | {r['reached_test']} | {r['bound_at_most_1']} | "
              f"{r['bound_at_most_0.1']} | {'yes' if r['power'] else 'NO'} | {fmt(r['smallest_bound'])} | "
              f"{fmt(r['reached_quantiles']['0.5'])} | {r['checked_thresholds']} | {worst_cell} | {verdict} |")
    print("\n### Pooled (for reference only: the verdict is per set)\n")
    print("| threshold t | null frames with bound <= t | promised (N t) | chance of as many |")
    print("|---|---|---|---|")
    for r in pooled["rows"]:
        if r["promised"] < 0.5 and r["observed"] == 0:
            continue
        print(f"| {r['threshold']:.0e} | {r['observed']} | {r['promised']:.1f} | {r['chance_of_as_many']:.2g} |")
    powered = [k for k, r in results.items() if r["power"]]
    print(f"\n{pooled['reached_test']} of the {n} null frames had a hypothesis reach the acceptance test; "
          f"sets with power: {len(powered)} of {len(results)}"
          f"{' (' + ', '.join(powered) + ')' if powered else ''}.")
    if broken:
        print(f"\nThe promise is BROKEN on: {', '.join(broken)}.")
    else:
        print("\nNo set breaks the promise at any checked threshold.")
    plot(out, results)
    sys.exit(1 if broken else 0)


def plot(out, results):
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("(no plot: python3-matplotlib is not installed)", file=sys.stderr)
        return
    fig, ax = plt.subplots(figsize=(6.5, 4.5), dpi=100)
    ts = THRESHOLDS
    for name, r in results.items():
        if not r["power"]:
            continue
        line, = ax.loglog(ts, [max(x["observed"], 0.5) / r["frames"] for x in r["rows"]], "o-", ms=3,
                          label=f"{name} ({r['frames']})")
    ax.loglog(ts, ts, "k--", lw=2, label="promised: t per frame")
    ax.set_xlabel("threshold t on the false-alarm bound")
    ax.set_ylabel("share of null frames with bound <= t")
    ax.set_title("Calibration per null set with power (0 drawn at 0.5 frames)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=6, loc="lower right")
    fig.tight_layout()
    fig.savefig(out + ".part.png")
    os.replace(out + ".part.png", out + ".png")


if __name__ == "__main__":
    main()
