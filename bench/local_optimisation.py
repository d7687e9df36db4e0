#!/usr/bin/python3
"""The local optimisation against the anytime search alone, from one experiments.py run.

    /usr/bin/python3 bench/local_optimisation.py RESULTS_DIR [RESULTS_DIR ...] [--out FILE.md]

Each RESULTS_DIR is a bench/experiments.py folder that ran the variants `backward` and
`backward_local` on the same targets, seeds and time limit (interleaved, so a noisy machine slows
both alike). Per folder (a patient): plans found by each; over the targets both solved, the median
and mean final cost, on how many targets the local optimisation ended cheaper, dearer or the same,
the median time to first plan, the median needle clearance of the final plans (the verifier's
measure), the plans kept and refused by the verifier during the searches (every candidate is
verified before it is kept, in both variants), and how many final plans came from the local
optimisation. It reads each folder's plans/ (the plan files), which the copies kept in
bench/results leave out; their comparison is kept there as compare.md and compare.json. Exits 1
when a folder lacks either variant.
"""
import argparse
import csv
import json
import statistics
import sys
from pathlib import Path

A, B = "backward", "backward_local"


def load(folder):
    rows = {}
    with open(folder / "runs.csv", newline="") as f:
        for r in csv.DictReader(f):
            rows.setdefault(r["variant"], {})[(int(r["seed"]), r["target"])] = r
    if A not in rows or B not in rows:
        sys.exit(f"local_optimisation.py: {folder}/runs.csv lacks the variant {A if A not in rows else B}")
    return rows


def plan(folder, variant, key):
    seed, target = key
    return json.loads((folder / "plans" / variant / f"s{seed}" / f"{target}.json").read_text())


def summarise(folder):
    rows = load(folder)
    a, b = rows[A], rows[B]
    found = {v: [k for k, r in rows[v].items() if r["found"] == "1"] for v in (A, B)}
    both = sorted(k for k in found[A] if k in set(found[B]))
    ca = [float(a[k]["cost"]) for k in both]
    cb = [float(b[k]["cost"]) for k in both]
    out = {"name": folder.name, "targets": len({k[1] for k in a}), "seeds": sorted({k[0] for k in a}),
           "found": {v: len(found[v]) for v in (A, B)}, "both": len(both)}
    if not both:
        return out
    out["median_cost"] = {A: statistics.median(ca), B: statistics.median(cb)}
    out["mean_cost"] = {A: statistics.mean(ca), B: statistics.mean(cb)}
    out["cheaper"] = sum(y < x - 1e-9 for x, y in zip(ca, cb))
    out["dearer"] = sum(y > x + 1e-9 for x, y in zip(ca, cb))
    out["same"] = len(both) - out["cheaper"] - out["dearer"]
    out["ttfp_median"] = {v: statistics.median(float(rows[v][k]["time_to_first_plan_s"]) for k in both) for v in (A, B)}
    for v in (A, B):
        clear, kept, refused, polished = [], 0, 0, 0
        for k in both:
            d = plan(folder, v, k)["details"]
            clear.append(d["verification"]["needle_clearance_mm"])
            kept += d["counters"].get("plans", 0)
            refused += d["counters"].get("plans_failing_verification", 0)
            polished += "local_optimisation" in d
        out.setdefault("clearance_median", {})[v] = statistics.median(clear)
        out.setdefault("verified", {})[v] = {"kept": kept, "refused": refused}
        out.setdefault("final_polished", {})[v] = polished
    return out


def table(results):
    lines = ["| patient | plans found (anytime / local) | median final cost | mean final cost | local cheaper / dearer / same "
             "| median TTFP (s) | median needle clearance (mm) | candidates verified: kept, refused | final plans polished |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in results:
        if "median_cost" not in r:
            lines.append(f"| {r['name']} | {r['found'][A]} / {r['found'][B]} | - | - | - | - | - | - | - |")
            continue
        f = lambda d, p=3: f"{d[A]:.{p}f} / {d[B]:.{p}f}"
        va, vb = r["verified"][A], r["verified"][B]
        lines.append(
            f"| {r['name']} | {r['found'][A]} / {r['found'][B]} | {f(r['median_cost'])} | {f(r['mean_cost'])} | "
            f"{r['cheaper']} / {r['dearer']} / {r['same']} | {f(r['ttfp_median'], 4)} | {f(r['clearance_median'])} | "
            f"{va['kept']}, {va['refused']} / {vb['kept']}, {vb['refused']} | {r['final_polished'][B]} of {r['both']} |")
    return "\n".join(lines) + "\n"


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("folders", nargs="+", type=Path)
    ap.add_argument("--out", type=Path)
    args = ap.parse_args()
    results = [summarise(f) for f in args.folders]
    text = ("# The local optimisation against the anytime search alone\n\nOver the targets both variants solved; "
            "each pair of figures is anytime / local.\n\n" + table(results))
    if args.out:
        args.out.write_text(text)
        args.out.with_suffix(".json").write_text(json.dumps(results, indent=1) + "\n")
    print(text, end="")


if __name__ == "__main__":
    main()
