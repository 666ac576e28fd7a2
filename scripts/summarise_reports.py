#!/usr/bin/python3
"""Prints the paper's Tables II-V beside ours from the evaluation reports
(report.json files written by `itertag evaluate`) under the given folder,
and the detection results of the real-photograph check (*_real_photos.jsonl).
Every figure, ours and the paper's (its `paper` field, from
crates/pipeline/src/paper.rs), is read from the reports.
Usage: summarise_reports.py REPORTS_DIR"""
import json
import os

import sys


def pct(v):
    return "n/a" if v is None else f"{100 * v:.1f}%"


def num(v):
    return "n/a" if v is None else f"{v:.2f}"


def load(root, name):
    path = os.path.join(root, name, "report.json")
    if not os.path.exists(path):
        return None
    with open(path) as f:
        return json.load(f)


def main(root):
    cases = ["knuckle", "pipe_flange", "bridging_link"]
    run_path = os.path.join(root, "run.json")
    if os.path.exists(run_path):
        with open(run_path) as f:
            run = json.load(f)
        print(f"\nRendered from seed {run['seed']}, {run['images']} images per dataset"
              f"{' (quick run: too few images for the figures to mean much)' if run.get('quick') else ''}; "
              f"real video: {run.get('real_video')}")
    plain = {c: load(root, f"{c}_evaluation") for c in cases}
    print("\n## Table II (paper's real images | ours, rendered test split)\n")
    keys = [
        ("candidate detection rate", "candidate_detection_rate"),
        ("false candidate rate", "false_candidate_rate"),
        ("filter true positive rate", "filter_true_positive_rate"),
        ("filter false positive rate", "filter_false_positive_rate"),
        ("after verification: marks reported right / marks detected", "verified_mark_true_positive_rate"),
        ("after verification: marks reported wrong / marks reported", "verified_mark_false_positive_rate"),
        ("true identification rate", "identification_rate"),
        ("full pipeline detection rate", "full_pipeline_detection_rate"),
    ]
    print("| measure | " + " | ".join(f"{c} paper | {c} ours" for c in cases) + " |")
    print("|---|" + "---|---|" * len(cases))
    for i, (name, key) in enumerate(keys):
        cells = []
        for c in cases:
            r = plain[c]
            paper = (r or {}).get("paper", {}).get("table2") or {}
            cells += [pct(paper.get(key)), pct(r.get(key)) if r else "n/a"]
        print(f"| {name} | " + " | ".join(cells) + " |")
    print("\n## Wrong identification and rejection rates, every dataset (target-free: any identification is wrong)\n")
    print("| use case | dataset | test images | full pipeline | wrong | rejected | median ms |")
    print("|---|---|---|---|---|---|---|")
    for c in cases + ["four_dots_video"]:
        for variant in ["", "_occluded", "_repeats", "_no_marks", "_erased"]:
            r = load(root, f"{c}{variant}_evaluation")
            if r is None:
                continue
            print(f"| {c} | {variant.strip('_') or 'plain'} | {r['test_images']} | {pct(r['full_pipeline_detection_rate'])} | "
                  f"{pct(r['wrong_identification_rate'])} | {pct(r['rejection_rate'])} | {num(r['timing_ms']['median_total'])} |")
    print("\n## Another part's marks in view (test images of one use case, labelled for another's model: any identification is wrong)\n")
    print("| model | images of | test images | wrong | rejected |")
    print("|---|---|---|---|---|")
    for c in cases:
        for other in cases:
            for variant in ["", "_occluded"]:
                r = load(root, f"{c}_sees_{other}{variant}_evaluation")
                if r is None:
                    continue
                print(f"| {c} | {other}{variant.replace('_', ' ')} | {r['test_images']} | "
                      f"{pct(r['wrong_identification_rate'])} | {pct(r['rejection_rate'])} |")
    kinds = [("decoys", "decoys"), ("spots20", "20-spot fields"), ("spots60", "60-spot fields"),
             ("near_misses", "near-misses (scored)")]
    calibration = {}
    if os.path.exists(os.path.join(root, "calibration.json")):
        with open(os.path.join(root, "calibration.json")) as f:
            calibration = json.load(f).get("sets", {})
    rows = [(c, k, name, load(root, f"{c}_impostor_{k}_evaluation")) for c in cases + ["four_dots_video"]
            for k, name in kinds]
    rows = [x for x in rows if x[3] is not None]
    if rows:
        print("\n## Impostor scenes (synth --impostor): look-alikes where a lie would come from\n")
        print("Decoys and spot fields are null sets (any identification is wrong); near-misses hold the part "
              "with 1-2 marks moved by 1-3 diameters (right: its unmoved marks, wrong: a moved mark under its id). "
              "'Reached the test': frames with a hypothesis whose bound was computed (reports/calibration.md).\n")
        print("| model | set | frames | right | wrong | rejected | reached the test | smallest bound | promise |")
        print("|---|---|---|---|---|---|---|---|---|")
        for c, k, name, r in rows:
            cal = calibration.get(f"{c}_impostor_{k}") or {}
            right = round((r["full_pipeline_detection_rate"] or 0) * r["test_images"])
            wrong = round(r["wrong_identification_rate"] * r["test_images"])
            smallest = cal.get("smallest_bound")
            verdict = "n/a" if not cal else ("BROKEN" if cal.get("breaks") else
                                             ("holds" if cal.get("power") else "holds (no power)"))
            print(f"| {c} | {name} | {r['test_images']} | {right if k == 'near_misses' else 'n/a'} | {wrong} | "
                  f"{pct(r['rejection_rate'])} | {cal.get('reached_test', 'n/a')} | "
                  f"{'n/a' if smallest is None else f'{smallest:.1e}'} | {verdict} |")
    real = [(c, os.path.join(root, f"{c}_real_photos.jsonl")) for c in cases]
    real = [(c, f) for c, f in real if os.path.exists(f)]
    if real:
        print("\n## Real photographs with no target (scikit-image's sample photographs and their negatives, "
              "720x576; scripts/real_photos.py): any identification is false\n")
        print("| model | images | identified (false) | rejected | not found | errors | closest chance bound | median ms |")
        print("|---|---|---|---|---|---|---|---|")
        for c, f in real:
            rows = [json.loads(line) for line in open(f) if line.strip()]
            count = lambda s: sum(r["status"] == s for r in rows)
            bounds = [r["best_false_alarm_bound"] for r in rows if r.get("best_false_alarm_bound") is not None]
            times = sorted(r["timing_ms"]["total"] for r in rows if "timing_ms" in r)
            median = times[len(times) // 2] if times else None
            print(f"| {c} | {len(rows)} | {count('identified')} | {count('rejected')} | {count('not_found')} | "
                  f"{count('error')} | {('%.2e' % min(bounds)) if bounds else 'n/a'} | {num(median)} |")
    video = load(root, "four_dots_video_evaluation")
    if video is not None:
        print("\n## Real 4-dot video (ViSP mire-2, 384x288; trained on its train frames, test split)\n")
        print("| test images | full pipeline | wrong | rejected | median ms | p95 ms |")
        print("|---|---|---|---|---|---|")
        print(f"| {video['test_images']} | {pct(video['full_pipeline_detection_rate'])} | "
              f"{pct(video['wrong_identification_rate'])} | {pct(video['rejection_rate'])} | "
              f"{num(video['timing_ms']['median_total'])} | {num(video['timing_ms']['p95_total'])} |")
    print("\n## Table III, verified pipeline (plain test split): true correspondence rate with mark k missing\n")
    for c in cases:
        r = plain[c]
        if r is None:
            continue
        occ = r["occlusion"]
        paper = r.get("paper", {}).get("occlusion", {})
        print(f"- {c} ({r['occlusion_views']} views): " + ", ".join(f"#{k} {pct(v)} [paper {pct(paper.get(k))}]" for k, v in occ.items())
              + f"; all present {pct(r['occlusion_all_present'])}; indistinguishable failures "
              + ", ".join(f"#{k}: {v}" for k, v in r["occlusion_indistinguishable"].items()))
    print("\n## Tables IV and V (accuracy: plain test split; precision: repeated poses)\n")
    names = ["e_t", "e_x", "e_y", "e_z", "e_R", "e_a", "e_b", "e_c"]
    print("| use case | " + " | ".join(f"{n} acc mean/max" for n in names) + " |")
    print("|---|" + "---|" * len(names))
    for c in cases:
        r = plain[c]
        if r is None:
            continue
        acc = r["pose"]["accuracy"]
        print(f"| {c} | " + " | ".join(f"{num(acc[n]['mean'])}/{num(acc[n]['max'])}" for n in names) + " |")
    print("\n| use case | " + " | ".join(f"{n} prec mean/max" for n in names) + " |")
    print("|---|" + "---|" * len(names))
    for c in cases:
        r = load(root, f"{c}_repeats_evaluation")
        if r is None:
            continue
        pr = r["pose"]["precision"]
        print(f"| {c} | " + " | ".join(f"{num(pr[n]['mean'])}/{num(pr[n]['max'])}" for n in names) + " |")
    print("\nPaper Tables IV/V (knuckle / pipe flange): e_t accuracy 1.26/0.82 mm mean, 2.50/1.44 max; "
          "precision 0.71/0.26 mean; e_R accuracy 1.84/1.50 deg mean. Full per-use-case tables with the paper's "
          "figures beside ours: reports/<use_case>*_evaluation/report.md")


def headline(root):
    """The README's results table: the paper beside ours, one column per use
    case and the real video, written to ROOT/results.md and printed."""
    cases = ["knuckle", "pipe_flange", "bridging_link"]
    plain = {c: load(root, f"{c}_evaluation") for c in cases}
    video = load(root, "four_dots_video_evaluation")
    run = {}
    if os.path.exists(os.path.join(root, "run.json")):
        with open(os.path.join(root, "run.json")) as f:
            run = json.load(f)

    def paper(c, key):
        r = plain.get(c) or {}
        return (r.get("paper", {}).get("table2") or {}).get(key)

    def worst_occlusion(r):
        occ = (r or {}).get("occlusion") or {}
        # With 4 marks, one missing leaves 3: no frame can have 4 right.
        if len(occ) <= 4:
            return None
        occ = [v for v in occ.values() if v is not None]
        return min(occ) if occ else None

    def paper_occlusion(c):
        occ = [v for v in ((plain.get(c) or {}).get("paper", {}).get("occlusion") or {}).values() if v is not None]
        return min(occ) if occ else None

    def wrong_everywhere(c):
        names = [f"{c}{v}_evaluation" for v in ["", "_occluded", "_repeats", "_no_marks", "_erased"]]
        names += [f"{c}_sees_{o}{v}_evaluation" for o in cases for v in ["", "_occluded"] if o != c]
        reports = [r for r in (load(root, n) for n in names) if r is not None]
        if not reports:
            return "n/a"
        wrong = sum(round(r["wrong_identification_rate"] * r["test_images"]) for r in reports)
        frames = sum(r["test_images"] for r in reports)
        return f"{wrong} of {frames}"

    def photos(c):
        f = os.path.join(root, f"{c}_real_photos.jsonl")
        if not os.path.exists(f):
            return "n/a"
        rows = [json.loads(line) for line in open(f) if line.strip()]
        return f"{sum(r['status'] == 'identified' for r in rows)} of {len(rows)}"

    def acc(r, key):
        v = (((r or {}).get("pose") or {}).get("accuracy") or {}).get(key) or {}
        return v.get("mean")

    lines = []
    lines.append(f"Seed {run.get('seed', '?')}, {run.get('images', '?')} images per rendered dataset"
                 f" ({plain['knuckle']['test_images'] if plain.get('knuckle') else '?'} test); "
                 f"the paper's figures are from its real images (bridging link: rendered). Cells: paper / ours.\n")
    cols = cases + ["four_dots_video"]
    lines.append("| measure | " + " | ".join(c.replace("_", " ") for c in cols) + " |")
    lines.append("|---|" + "---|" * len(cols))
    rows = [
        ("false candidate rate (data hardness)", lambda c, r: (paper(c, "false_candidate_rate"), r.get("false_candidate_rate"))),
        ("filter true positive rate", lambda c, r: (paper(c, "filter_true_positive_rate"), r.get("filter_true_positive_rate"))),
        ("full pipeline detection rate", lambda c, r: (paper(c, "full_pipeline_detection_rate"), r.get("full_pipeline_detection_rate"))),
        ("one mark missing, worst mark (Table III)", lambda c, r: (paper_occlusion(c), worst_occlusion(r))),
    ]
    for name, f in rows:
        cells = []
        for c in cols:
            r = video if c == "four_dots_video" else plain.get(c)
            if r is None:
                cells.append("n/a")
                continue
            p, o = f(c, r) if c != "four_dots_video" else (None, f("knuckle", r)[1])
            cells.append(f"{pct(p)} / {pct(o)}")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    occl = [load(root, f"{c}_occluded_evaluation") for c in cases]
    lines.append("| full pipeline, occluded (rate over identifiable frames) | " + " | ".join(
        "n/a" if r is None else f"n/a / {pct(r['full_pipeline_detection_rate'])} "
        f"({pct(r.get('full_pipeline_detection_rate_identifiable'))})" for r in occl) + " | n/a |")
    lines.append("| wrong identifications, every set (own, target-free, other parts' marks) | " + " | ".join(
        f"n/a / {wrong_everywhere(c)}" for c in cols) + " |")
    def impostors(c):
        reports = [load(root, f"{c}_impostor_{k}_evaluation") for k in ("decoys", "spots20", "spots60", "near_misses")]
        reports = [r for r in reports if r is not None]
        if not reports:
            return "n/a"
        wrong = sum(round(r["wrong_identification_rate"] * r["test_images"]) for r in reports)
        return f"{wrong} of {sum(r['test_images'] for r in reports)}"
    lines.append("| wrong identifications, impostor scenes (decoys, spot fields, near-misses) | " + " | ".join(
        f"n/a / {impostors(c)}" for c in cols) + " |")
    lines.append("| identified real photographs without a target | " + " | ".join(
        f"n/a / {photos(c)}" for c in cols) + " |")
    lines.append("| translation error e_t, mean (mm) | " + " | ".join(
        f"{num(p)} / {num(acc(video if c == 'four_dots_video' else plain.get(c), 'e_t'))}"
        for c, p in zip(cols, [1.26, 0.82, None, None])) + " |")
    def tracking(c):
        scores = []
        for mode in ("tracked", "tracked_full"):
            path = os.path.join(root, f"{c}_{mode}_score.json")
            if not os.path.exists(path):
                return "n/a"
            with open(path) as f:
                scores.append(json.load(f))
        t, full = scores
        return (f"n/a / {t['identified_right']} / {full['identified_right']} of {t['test_images']} "
                f"({t['identified_wrong']} / {full['identified_wrong']} wrong)")
    lines.append("| video tracking: right frames, tracked / frame by frame (wrong) | " + " | ".join(
        tracking(c) for c in cols) + " |")
    def camera_chain():
        path = os.path.join(root, "camera_chain.json")
        if not os.path.exists(path):
            return "n/a"
        with open(path) as f:
            record = json.load(f)
        degraded = [v for v in record.values() if v.get("chain") or v.get("video")]
        worst, wrong = [], 0
        for key in ("clean", "augment", "matching"):
            cells = [v[key] for v in degraded if v.get(key) and "rate" in v[key]]
            wrong += sum(c["wrong"] for c in cells)
            worst.append(pct(min(c["rate"] for c in cells)) if cells else "n/a")
        return (f"n/a / worst of {len(degraded)}: {worst[0]} / {worst[1]} / {worst[2]} "
                f"({wrong} wrong)")
    lines.append("| camera chains (degraded copies of the video): clean-trained / --augment / "
                 "trained on the variant | n/a | n/a | n/a | " + camera_chain() + " |")
    text = "\n".join(lines) + "\n"
    with open(os.path.join(root, "results.md"), "w") as f:
        f.write(text)
    print("\n## Headline (reports/results.md)\n")
    print(text)


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "reports")
    headline(sys.argv[1] if len(sys.argv) > 1 else "reports")
