#!/usr/bin/python3
"""Two runs of bench/experiments.py on the same targets, side by side: a baseline and a change.

    /usr/bin/python3 bench/compare_runs.py BASE_DIR CHANGED_DIR [--variant V] [--out FILE.md]

Each DIR is an experiments.py results folder (runs.csv). For one variant (default: the only one
both ran) it gives success over all targets and over the targets that any run of either solved
(the "solvable" set), the mean and median time to first plan over the runs both solved, and every
target the baseline solved in some run that the change never does, with the change's miss reason;
`--must-name WORDS` makes the script fail (exit 1) when such a lost target's reason does not
contain WORDS (the bronchoscope issue's rule: a target lost to the smooth scope names its bend).
"""

import argparse
import csv
import statistics
import sys
from pathlib import Path


def runs(folder, variant):
    path = Path(folder) / "runs.csv"
    if not path.exists():
        sys.exit(f"compare_runs.py: no {path}")
    with open(path, newline="") as f:
        rows = [r for r in csv.DictReader(f) if variant is None or r["variant"] == variant]
    return rows


def only_variant(a, b):
    common = {r["variant"] for r in a} & {r["variant"] for r in b}
    if len(common) != 1:
        sys.exit(f"compare_runs.py: give --variant (both ran {sorted(common) or 'none in common'})")
    return common.pop()


def summary(rows):
    targets = sorted({r["target"] for r in rows})
    seeds = sorted({int(r["seed"]) for r in rows})
    found = {(r["target"], int(r["seed"])): float(r["time_to_first_plan_s"]) for r in rows if r["found"] == "1"}
    reasons = {(r["target"], int(r["seed"])): r["reason"] for r in rows if r["found"] != "1"}
    return targets, seeds, found, reasons


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("base")
    ap.add_argument("changed")
    ap.add_argument("--variant")
    ap.add_argument("--out", help="write the report here (markdown) as well as printing it")
    ap.add_argument("--must-name", help="a lost target's reason must contain this")
    args = ap.parse_args()
    a_all, b_all = runs(args.base, None), runs(args.changed, None)
    variant = args.variant or only_variant(a_all, b_all)
    a, b = [r for r in a_all if r["variant"] == variant], [r for r in b_all if r["variant"] == variant]
    ta, sa, fa, _ = summary(a)
    tb, sb, fb, rb = summary(b)
    if ta != tb or sa != sb:
        sys.exit("compare_runs.py: the two runs have different targets or seeds")
    solvable = sorted({t for t, _ in fa} | {t for t, _ in fb})
    lines = [f"# {Path(args.changed).name} against {Path(args.base).name} ({variant})", "",
             f"{len(ta)} targets, seeds {', '.join(map(str, sa))}; solvable: the {len(solvable)} targets some run of "
             "either solved.", "",
             "| run | successes per seed (of all) | of the solvable | targets with a plan | TTFP mean (s) | "
             "median (s) | TTFP mean over runs both solved (s) |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    both = sorted(set(fa) & set(fb))
    for name, f in ((Path(args.base).name, fa), (Path(args.changed).name, fb)):
        per_seed = [sum(1 for t in ta if (t, s) in f) for s in sa]
        solv = [sum(1 for t in solvable if (t, s) in f) for s in sa]
        times = list(f.values())
        mean = statistics.mean(times) if times else float("nan")
        med = statistics.median(times) if times else float("nan")
        both_mean = statistics.mean(f[k] for k in both) if both else float("nan")
        lines.append(f"| {name} | {', '.join(map(str, per_seed))} of {len(ta)} | {', '.join(map(str, solv))} of "
                     f"{len(solvable)} | {len({t for t, _ in f})} | {mean:.3f} | {med:.3f} | {both_mean:.3f} |")
    lost = [t for t in ta if any((t, s) in fa for s in sa) and not any((t, s) in fb for s in sb)]
    gained = [t for t in ta if any((t, s) in fb for s in sb) and not any((t, s) in fa for s in sa)]
    lines += ["", f"Targets the change gained: {', '.join(gained) or 'none'}.", "",
              f"Targets the baseline solved and the change never does: {len(lost)}."]
    bad = []
    for t in lost:
        reason = rb.get((t, sb[0]), "")
        named = args.must_name is None or args.must_name in reason
        if not named:
            bad.append(t)
        lines.append(f"- {t}: {reason[:600]}")
    text = "\n".join(lines) + "\n"
    print(text)
    if args.out:
        Path(args.out).write_text(text)
    if bad:
        print(f"compare_runs.py: lost targets whose reason does not name '{args.must_name}': {', '.join(bad)}",
              file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
