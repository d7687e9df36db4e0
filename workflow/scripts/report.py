#!/usr/bin/python3
"""The cohort's report: every scan x robot x target in summary.csv, report.md with success, time to
first plan and the reach share per lobe per robot variant, success-over-time plots (through
bench/experiments.py's measures) and one OMPL-style benchmark log per scan.

Run by the workflow's last rule (workflow/Snakefile) in the cohort's output folder."""
import argparse
import csv
import datetime
import json
import statistics
import sys
from pathlib import Path

FIELDS = ["scan", "robot", "target", "x", "y", "z", "found", "time_to_first_plan_s", "cost", "reason", "region",
          "outcome", "miss", "planning_time_s", "margin", "margin_least_mm", "margin_direction_deg"]
OUTCOMES = ["reached", "out_of_reach", "walled_in", "not_plannable"]


def read_rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def write_atomic(path, text):
    tmp = Path(str(path) + ".partial")
    tmp.write_text(text)
    tmp.replace(path)


def pct(a, b):
    return f"{100.0 * a / b:.1f} %" if b else "n/a"


def manifests_span(out, scans, robots):
    """Wall time of the cohort's jobs: first start to last finish, from the stages' manifests."""
    starts, ends, busy = [], [], 0.0
    for s in scans:
        for r in robots:
            ws = out / s / r
            files = [ws / st / "manifest.json" for st in ("phantom", "segmentation", "skeleton", "reach")]
            files += sorted((ws / "cohort" / "shards").glob("*/manifest.json"))
            for m in files:
                if not m.exists():
                    continue
                j = json.loads(m.read_text())
                end = datetime.datetime.fromisoformat(j["finished_at"].replace("Z", "+00:00"))
                starts.append(end - datetime.timedelta(seconds=j["wall_time_s"]))
                ends.append(end)
                busy += j["wall_time_s"]
    if not starts:
        return None, busy
    return (max(ends) - min(starts)).total_seconds(), busy


def lobe_table(scan, robots, atlases):
    regions = []
    for r in robots:
        for name, v in atlases[(scan, r)]["per_region"].items():
            if name not in regions and v["label"] != 0:
                regions.append(name)
    head = "| lobe | targets | " + " | ".join(f"{r} reached" for r in robots)
    if len(robots) > 1:
        head += " | " + " | ".join(f"{r} adds" for r in robots[1:])
    lines = [head + " |", "|" + " --- |" * (2 + len(robots) + max(0, len(robots) - 1))]
    for name in sorted(regions):
        per = [atlases[(scan, r)]["per_region"].get(name, {}) for r in robots]
        n = per[0].get("targets", 0)
        # Reached, and of the targets reached robustly (a margin of at least 2 mm and 3 degrees).
        cells = [f"{pct(p.get('reached', 0), p.get('targets', 0))} ({pct(p.get('reached_robust', 0), p.get('targets', 0))} "
                 "robust)" for p in per]
        adds = [f"{100.0 * (p.get('reached', 0) - per[0].get('reached', 0)) / n:+.1f} pp" if n else "n/a"
                for p in per[1:]]
        lines.append(f"| {name} | {n} | " + " | ".join(cells + adds) + " |")
    return lines


def misses_table(scan, robots, atlases):
    lines = ["| robot | lobe | " + " | ".join(OUTCOMES) + " | miss reasons |", "|" + " --- |" * (3 + len(OUTCOMES))]
    for r in robots:
        for name, v in sorted(atlases[(scan, r)]["per_region"].items()):
            reasons = ", ".join(f"{k} {n}" for k, n in sorted(v.get("misses", {}).items()))
            lines.append(f"| {r} | {name} | " + " | ".join(str(v.get(o, 0)) for o in OUTCOMES) + f" | {reasons} |")
    return lines


def scan_summary(rows):
    n = len(rows)
    found = [r for r in rows if r["found"] == "1"]
    ttf = [float(r["time_to_first_plan_s"]) for r in found]
    return (n, len(found), statistics.fmean(ttf) if ttf else None, statistics.median(ttf) if ttf else None)


def plots(out, scan, robots, rows_by_robot, seed):
    """Success over time per robot variant, with bench/experiments.py's analysis and plots."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))
    import experiments
    rows, target_ids = [], []
    for r in robots:
        for row in rows_by_robot[r]:
            ok = row["found"] == "1"
            rows.append({"variant": r, "seed": seed, "target": row["target"], "found": row["found"],
                         "time_to_first_plan_s": row["time_to_first_plan_s"] or "0", "cost": row["cost"] or "0",
                         "planning_time_s": row["planning_time_s"],
                         "history": f"{row['time_to_first_plan_s']}:{row['cost']}" if ok else ""})
    target_ids = [row["target"] for row in rows_by_robot[robots[0]]]
    horizon = max([float(r["planning_time_s"] or 0) for r in rows] + [1e-3])
    _, grid, succ, cost = experiments.analyse(rows, robots, [seed], target_ids, horizon)
    d = out / "plots" / scan
    d.mkdir(parents=True, exist_ok=True)
    files = [f"plots/{scan}/{f}" for f in experiments.plots(d, scan, grid, succ, cost, robots)]
    if ttf_histogram(d / "time_to_first_plan.png", scan, robots, rows_by_robot):
        files.append(f"plots/{scan}/time_to_first_plan.png")
    return files


def ttf_histogram(path, scan, robots, rows_by_robot):
    """How long the found plans took: a histogram on log-spaced bins, one outline per robot."""
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        import numpy as np
    except ImportError:
        return False
    times = {r: [float(x["time_to_first_plan_s"]) for x in rows_by_robot[r] if x["found"] == "1"] for r in robots}
    every = [t for ts in times.values() for t in ts if t > 0]
    if not every:
        return False
    bins = np.geomspace(min(every), max(every) * 1.001 + 1e-9, 30)
    fig, ax = plt.subplots(figsize=(6, 4))
    for r in robots:
        ax.hist([max(t, bins[0]) for t in times[r]], bins=bins, histtype="step", linewidth=1.8,
                label=f"{r} ({len(times[r])} plans)")
    ax.set_xscale("log")
    ax.set_xlabel("time to first plan (s)")
    ax.set_ylabel("targets")
    ax.set_title(f"{scan}: time to first plan")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return True


def ompl_log(out, scan, robots, rows_by_robot, cfg):
    """An OMPL benchmark log of one scan: each robot variant a planner, each target a run."""
    d = out / "ompl"
    d.mkdir(exist_ok=True)
    lines = ["OMPL version 1.5.2", f"Experiment cohort-{scan}", "1 experiment properties", f"scan = {scan}",
             "Running on lungplan cohort", f"Starting at {datetime.datetime.now(datetime.timezone.utc).isoformat()}",
             "<<<|", f"lungplan cohort {cfg['cohort']}", "|>>>", "<<<|", "|>>>", f"{cfg.get('seed', 1)} is the random seed",
             "0 seconds per run", "0 MB per run", f"{len(rows_by_robot[robots[0]])} runs per planner",
             "0 seconds spent to collect the data", "1 enum type",
             "status|Unknown status|Invalid start|Invalid goal|Unrecognized goal type|Timeout|Approximate solution|"
             "Exact solution|Crash|Abort", f"{len(robots)} planners"]
    for r in robots:
        runs = rows_by_robot[r]
        lines += [f"lungplan_{r}", "0 common properties", "5 properties for each run", "best cost REAL",
                  "solved BOOLEAN", "status ENUM", "time REAL", "time to first plan REAL", f"{len(runs)} runs"]
        for row in runs:
            ok = row["found"] == "1"
            status = 6 if ok else (2 if row["outcome"] == "not_plannable" else 4)
            lines.append(f"{row['cost'] if ok else ''}; {int(ok)}; {status}; {row['planning_time_s']}; "
                         f"{row['time_to_first_plan_s'] if ok else ''}; ")
        lines += ["0 progress properties for each run", f"{len(runs)} runs"] + ["" for _ in runs] + ["."]
    write_atomic(d / f"{scan}.log", "\n".join(lines) + "\n")
    return f"ompl/{scan}.log"


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--workflow-config", required=True)
    ap.add_argument("--out", required=True)
    args = ap.parse_args()
    cfg = json.loads(Path(args.workflow_config).read_text())
    out = Path(args.out)
    scans, robots = sorted(cfg["scans"]), cfg["robots"]
    all_rows, atlases, by = [], {}, {}
    for s in scans:
        for r in robots:
            rows = read_rows(out / s / r / "cohort" / "results.csv")
            by[(s, r)] = rows
            all_rows += rows
            atlases[(s, r)] = json.loads((out / s / r / "cohort" / "atlas.json").read_text())
    with open(out / "summary.csv.partial", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=FIELDS, extrasaction="ignore")
        w.writeheader()
        w.writerows(all_rows)
    Path(out / "summary.csv.partial").replace(out / "summary.csv")
    run_cfg = json.loads("\n".join(
        (out / ".cohort" / "configs" / scans[0] / f"{robots[0]}.yaml").read_text().splitlines()[1:]))
    seed = run_cfg.get("planner", {}).get("seed", 1)
    span, busy = manifests_span(out, scans, robots)
    md = [f"# Cohort report: {cfg['cohort']}", "",
          f"lungplan {cfg['version']}; {len(scans)} scan(s) x {len(robots)} robot variant(s), "
          f"{len(all_rows)} scan x robot x target rows in `summary.csv` (coordinates LPS, mm).",
          f"Planner settings (shared): `{json.dumps(run_cfg.get('planner', {}), sort_keys=True)}`; "
          f"{cfg['threads_per_job']} thread(s) per job, {cfg['shard_size']} targets per shard.",
          "", f"Jobs' wall time, first start to last finish: {span:.1f} s; sum over jobs {busy:.1f} s."
          if span is not None else "", "",
          "| scan | robot | targets | with a plan | out of reach | walled in | not plannable | "
          "time to first plan, mean / median (s) |", "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for s in scans:
        for r in robots:
            n, f, mean, med = scan_summary(by[(s, r)])
            count = {o: sum(1 for row in by[(s, r)] if row["outcome"] == o) for o in OUTCOMES}
            times = f"{mean:.4f} / {med:.4f}" if mean is not None else "n/a"
            md.append(f"| {s} | {r} | {n} | {f} ({pct(f, n)}) | {count['out_of_reach']} | {count['walled_in']} | "
                      f"{count['not_plannable']} | {times} |")
    for s in scans:
        md += ["", f"## {s}", "", "Share of each lobe's targets reached, per robot variant "
               "(and what each variant adds over the first, in percentage points):", ""]
        md += lobe_table(s, robots, atlases)
        md += ["", "Outcomes and miss reasons per lobe:", ""] + misses_table(s, robots, atlases)
        rows_by_robot = {r: by[(s, r)] for r in robots}
        pngs = [f"{s}/{r}/cohort/{v['png']}" for r in robots for v in atlases[(s, r)]["per_region"].values()
                if "png" in v]
        md += ["", "Atlas label maps (load over the CT in 3D Slicer; 1 reached, 2 out of reach, 3 walled in, "
               "4 not plannable): " + ", ".join(f"`{s}/{r}/cohort/atlas.nii.gz`" for r in robots) + "."]
        md += ["", " ".join(f"![{p}]({p})" for p in pngs)]
        figures = plots(out, s, robots, rows_by_robot, seed)
        md += ["", " ".join(f"![{p}]({p})" for p in figures)]
        md += ["", f"OMPL-style log (Planner Arena): `{ompl_log(out, s, robots, rows_by_robot, cfg)}`."]
    write_atomic(out / "report.md", "\n".join(md) + "\n")


if __name__ == "__main__":
    main()
