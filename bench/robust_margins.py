#!/usr/bin/python3
"""Risk against robust (planner.cost) in a bench/experiments.py folder: success, margins, risk, time.

    /usr/bin/python3 bench/robust_margins.py RESULTS_DIR [--out DIR]

RESULTS_DIR holds runs.csv and plans/<variant>/s<seed>/<id>.json of backward_risk and one or more
robust variants (bench/experiments.py --variants backward_risk,backward_robust[,backward_robust_m2,..]:
the sweep of planner.min_margin_mm), each compared with backward_risk. Per variant: runs,
plans found (over all targets, and over the targets either variant solved), the median margin of
the found plans (the least of the millimetre errors: the tube's base, the bronchoscope tip along and
across its axis, the tube's depth; and the tube's direction), how many are robust (at least 3 mm and
3 degrees) and how many not fragile (at least 2 mm and 3 degrees, the review's flag), the median
risk integral (details.risk_cost, or the cost of a risk plan) and the median
time to first plan; then the ratios robust / risk, and, paired over the targets both found, the
median extra risk and the median of (robust + 1) / (risk + 1). Writes margins.csv (one row per run) and
summary.md to --out (default RESULTS_DIR).
"""

import argparse
import csv
import glob
import json
import statistics
from pathlib import Path

BASE = "backward_risk"
ROBUST = ("backward_robust", "backward_robust_m2", "backward_robust_m1")
MM_ERRORS = ("base_mm", "tip_along_mm", "tip_across_mm", "depth_mm")


def plan_row(d, run):
    row = {"variant": run["variant"], "seed": run["seed"], "target": run["target"], "found": run["found"],
           "time_to_first_plan_s": run["time_to_first_plan_s"]}
    if run["found"] != "1":
        return row
    files = glob.glob(str(d / "plans" / run["variant"] / f"s{run['seed']}" / f"{run['target']}.json"))
    if not files:
        return row
    j = json.load(open(files[0]))
    m = j["details"].get("margin", {})
    least = min((m[k] for k in MM_ERRORS if k in m), default=0.0)
    row.update(risk_cost=j["details"].get("risk_cost", j["cost"]), least_mm=least,
               direction_deg=m.get("direction_deg", 0.0), witnesses=len(m.get("witnesses", [])))
    return row


def median(xs):
    return statistics.median(xs) if xs else float("nan")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("results")
    ap.add_argument("--out", default="")
    a = ap.parse_args()
    d = Path(a.results)
    out = Path(a.out) if a.out else d
    out.mkdir(parents=True, exist_ok=True)
    runs = [r for r in csv.DictReader(open(d / "runs.csv")) if r["variant"] in (BASE,) + ROBUST]
    variants = [v for v in (BASE,) + ROBUST if any(r["variant"] == v for r in runs)]
    if BASE not in variants or len(variants) < 2:
        raise SystemExit(f"robust_margins.py: {d / 'runs.csv'} needs {BASE} and a robust variant")
    rows = [plan_row(d, r) for r in runs]
    fields = ["variant", "seed", "target", "found", "time_to_first_plan_s", "risk_cost", "least_mm", "direction_deg",
              "witnesses"]
    with open(out / "margins.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=fields)
        w.writeheader()
        for r in rows:
            w.writerow({k: r.get(k, "") for k in fields})
    solvable = {(r["seed"], r["target"]) for r in rows if r["found"] == "1"}
    stats = {}
    lines = ["| variant | runs | found | found of solvable | median margin (mm) | median margin (deg) | robust plans "
             "| not fragile | median risk | median time to first plan (s) |", "|" + " --- |" * 10]
    for v in variants:
        mine = [r for r in rows if r["variant"] == v]
        found = [r for r in mine if r["found"] == "1" and "risk_cost" in r]
        s = {"runs": len(mine), "found": len(found),
             "found_of_solvable": len(found) / len(solvable) if solvable else float("nan"),
             "margin_mm": median([r["least_mm"] for r in found]),
             "margin_deg": median([r["direction_deg"] for r in found]),
             "robust": sum(1 for r in found if r["least_mm"] >= 3 and r["direction_deg"] >= 3),
             "not_fragile": sum(1 for r in found if r["least_mm"] >= 2 and r["direction_deg"] >= 3),
             "risk": median([r["risk_cost"] for r in found]),
             "ttfp": median([float(r["time_to_first_plan_s"]) for r in found])}
        stats[v] = s
        lines.append(f"| {v} | {s['runs']} | {s['found']} | {100 * s['found_of_solvable']:.0f} % | {s['margin_mm']:g} | "
                     f"{s['margin_deg']:g} | {s['robust']} | {s['not_fragile']} | {s['risk']:.3f} | {s['ttfp']:.4f} |")
    # Paired, per target both found: the extra risk each plan pays for its margin.
    by = {v: {(x["seed"], x["target"]): x["risk_cost"] for x in rows if x["variant"] == v and "risk_cost" in x}
          for v in variants}
    r = stats[BASE]
    lines.append("")
    for v in variants[1:]:
        b = stats[v]
        if r["risk"] > 0 and r["ttfp"] > 0:
            lines.append(f"{v} / {BASE}: success {b['found'] - r['found']:+d} plans of {r['runs']} runs; median risk "
                         f"x{b['risk'] / r['risk']:.2f}; median time to first plan x{b['ttfp'] / r['ttfp']:.2f}")
        both = [k for k in by[BASE] if k in by[v]]
        extra = [by[v][k] - by[BASE][k] for k in both]
        ratio = [(by[v][k] + 1) / (by[BASE][k] + 1) for k in both]
        if both:
            lines.append(f"  paired over {len(both)} targets both found: median extra risk {median(extra):+.3f} "
                         f"(mm x risk), median ({v} + 1) / (risk + 1) {median(ratio):.3f}")
    (out / "summary.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
