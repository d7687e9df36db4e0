#!/usr/bin/python3
"""What a planner change cost or bought, target by target, from an experiments run's runs.csv.

    /usr/bin/python3 bench/rule_cost.py bench/results/med-mpd-p5 --new backward --old backward_vessels

For two variants: targets with a plan per seed under each, the targets only one of them solved
(with any seed), and for the targets the new one lost, its reason (the first seed's), grouped by
its leading words. Prints Markdown.
"""

import argparse
import csv
import re
from collections import Counter, defaultdict
from pathlib import Path


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("results")
    ap.add_argument("--new", default="backward")
    ap.add_argument("--old", default="backward_vessels")
    a = ap.parse_args()
    rows = list(csv.DictReader(open(Path(a.results) / "runs.csv")))
    by = defaultdict(dict)
    for r in rows:
        by[r["variant"]][(int(r["seed"]), r["target"])] = r
    targets = sorted({t for (_, t) in by[a.new]} | {t for (_, t) in by[a.old]}, key=lambda t: (len(t), t))
    seeds = sorted({s for (s, _) in by[a.new]})

    def solved(v):
        return {t for (s, t), r in by[v].items() if r["found"] == "1"}

    def per_seed(v):
        return [sum(1 for t in targets if by[v].get((s, t), {}).get("found") == "1") for s in seeds]

    sn, so = solved(a.new), solved(a.old)
    print(f"| variant | targets with a plan (any seed) | per seed |")
    print("| --- | --- | --- |")
    for v, s in ((a.old, so), (a.new, sn)):
        print(f"| {v} | {len(s)} of {len(targets)} | {', '.join(map(str, per_seed(v)))} |")
    lost, gained = sorted(so - sn, key=lambda t: (len(t), t)), sorted(sn - so, key=lambda t: (len(t), t))
    print(f"\nSolved by {a.old} only: {', '.join(lost) or 'none'}; by {a.new} only: {', '.join(gained) or 'none'}.\n")
    kinds = Counter()
    for t in lost:
        r = by[a.new].get((seeds[0], t), {})
        reason = r.get("reason", "") or r.get("status", "")
        head = re.split(r"[:;(]", reason)[0].strip()
        kinds[head] += 1
        print(f"- {t} ({r.get('region', '')}): {reason}")
    if kinds:
        print("\nBy reason: " + "; ".join(f"{k}: {n}" for k, n in kinds.most_common()))


if __name__ == "__main__":
    main()
