#!/usr/bin/python3
"""Cohort throughput against workers: one scan's reachability atlas planned by `lungplan cohort`
with 1 local job, then with 2, on the same prepared workspace (the planning shards, the atlas and
the report are redone; segmentation, skeleton and reach are fresh and skipped).

  /usr/bin/python3 bench/cohort_scaling.py --data ../shared/data [--patient 5] [--spacing 10]

Writes bench/results/cohort-scaling/{runs.json,report.md}. The issue's goal: 2 jobs take at most
0.6x the time of 1. The atlas of both runs must be the same (seeded, iteration-limited)."""
import argparse
import csv
import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def cohort_config(data, patient, spacing, shard):
    d = Path(data).resolve() / "med-mpd" / f"Patient{patient}"
    masks = {"airways": "bronchialTree", "vessels": "vessels", "lung": "pleuralBoundary", "fissures": "fissures"}
    lines = ["output: out", "scans:", f"  - id: p{patient}", "    input:", "      masks:"]
    lines += [f"        {k}: {d / (v + '.nii.gz')}" for k, v in masks.items()]
    lines += [f"    targets: {{atlas: {{spacing_mm: {spacing}}}}}",
              "planner: {time_limit: 60, iteration_limit: 5000, first_only: true, seed: 1}",
              f"shard_size: {shard}", ""]
    return "\n".join(lines)


def run(bin_dir, cfg, jobs):
    t0 = time.monotonic()
    p = subprocess.run([str(bin_dir / "lungplan"), "cohort", str(cfg), "--jobs", str(jobs)], capture_output=True,
                       text=True)
    if p.returncode != 0:
        sys.exit(f"cohort_scaling: lungplan cohort --jobs {jobs} failed ({p.returncode}):\n{p.stderr[-3000:]}")
    return time.monotonic() - t0, p.stderr


def clear_planning(out):
    for d in out.glob("*/*/cohort/shards"):
        shutil.rmtree(d)
    for f in list(out.glob("*/*/cohort/results.csv")) + list(out.glob("*/*/cohort/atlas.*")) + \
            [out / "summary.csv", out / "report.md"]:
        f.unlink(missing_ok=True)


def untimed(path):
    with open(path, newline="") as f:
        return [{k: v for k, v in r.items() if k not in ("time_to_first_plan_s", "planning_time_s")}
                for r in csv.DictReader(f)]


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--data", required=True)
    ap.add_argument("--bin", default=str(ROOT / "build/bin"))
    ap.add_argument("--patient", type=int, default=5)
    ap.add_argument("--spacing", type=float, default=10)
    ap.add_argument("--shard-size", type=int, default=500)
    ap.add_argument("--work", default="/tmp/lungplan-cohort-scaling")
    ap.add_argument("--out", default=str(ROOT / "bench/results/cohort-scaling"))
    a = ap.parse_args()
    work, bin_dir = Path(a.work), Path(a.bin).resolve()
    work.mkdir(parents=True, exist_ok=True)
    cfg = work / "cohort.yaml"
    cfg.write_text(cohort_config(a.data, a.patient, a.spacing, a.shard_size))
    out = work / "out"
    prep, _ = run(bin_dir, cfg, 2)  # the workspace, once
    times, summaries = {}, {}
    for jobs in (1, 2):
        clear_planning(out)
        times[jobs], _ = run(bin_dir, cfg, jobs)
        summaries[jobs] = untimed(out / "summary.csv")
        print(f"cohort_scaling: {jobs} job(s): {times[jobs]:.1f} s", flush=True)
    targets = json.loads((out / f"p{a.patient}" / "targets" / "targets.json").read_text())
    ratio = times[2] / times[1]
    res = {"patient": a.patient, "spacing_mm": a.spacing, "shard_size": a.shard_size, "targets": targets["targets"],
           "shards": targets["shards"], "first_run_s": prep, "seconds": times, "ratio_2_over_1": ratio,
           "same_results": summaries[1] == summaries[2],
           "found": sum(1 for r in summaries[2] if r["found"] == "1")}
    dest = Path(a.out)
    dest.mkdir(parents=True, exist_ok=True)
    (dest / "runs.json").write_text(json.dumps(res, indent=1) + "\n")
    md = [f"# Cohort throughput: Med-MPD Patient {a.patient}'s atlas at {a.spacing:g} mm", "",
          f"`/usr/bin/python3 bench/cohort_scaling.py --data ../shared/data --patient {a.patient}`; "
          f"{res['targets']} targets in {res['shards']} shards of {a.shard_size}, 5000 iterations per target, "
          "one thread per job, the paper's robot; the planning, atlas and report redone on a prepared workspace.",
          "", "| local jobs | wall time (s) |", "| --- | --- |",
          f"| 1 | {times[1]:.1f} |", f"| 2 | {times[2]:.1f} |", "",
          f"2 jobs take {ratio:.2f}x the time of 1 (goal: at most 0.6x). Same atlas with 1 and 2 jobs: "
          f"{'yes' if res['same_results'] else 'NO'}; {res['found']} of {res['targets']} targets reached.", ""]
    (dest / "report.md").write_text("\n".join(md))
    print("\n".join(md))
    return 0 if res["same_results"] else 1


if __name__ == "__main__":
    sys.exit(main())
