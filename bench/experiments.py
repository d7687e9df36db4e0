#!/usr/bin/python3
"""The paper's planning experiments (Section V) on a prepared workspace, every variant in one run.

    /usr/bin/python3 bench/experiments.py --workspace out/med-mpd-p5 --name med-mpd-p5

Random targets inside the lungs (at least --margin mm beyond the collision distance; per lobe
where the workspace has lobes), R repetitions with different seeds, a time limit per run, and
the variants: the backward planner, the forward baseline, and the backward planner without the
B bias (pr_bias 0), without the geometric constraints and without aiming the tubes at B (the
paper's tube along the node's tangent only; without aiming there are no shots either), each of
these three with the share of one-arc shots the planner had before stop 14 (pr_shot 0.2) and
compared with the backward planner at that share (backward_few_shots). Runs are interleaved (target chunk by
chunk, every variant and seed in turn) so that a noisy machine slows all variants alike.

Everything goes to --out/NAME/: targets.csv, runs.csv (one row per variant, seed and target),
plans/<variant>/s<seed>/<id>.json, summary.json, report.md with the plots (PNG), and OMPL
benchmark logs (ompl/<target>.log) that ompl_benchmark_statistics and Planner Arena read.
Interrupt it at any time: the next run picks up every finished target, including those of the
interrupted chunk, and only plans what is missing. --report-only redoes the analysis. After a
change to a planner, --redo VARIANTS drops those variants' runs first (give it once: a resumed
run with --redo would start them over again).
"""

import argparse
import csv
import json
import math
import os
import shutil
import socket
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

VARIANTS = {
    # The backward planner as configured by default: the tube kept in the target's lobe
    # (planner.tube_region lobe).
    "backward": {"planner": "backward"},
    # The same under the paper's tube rule (clear of large vessels only), the rule every variant
    # below was run under: the baseline the lobe rule is compared with.
    "backward_vessels": {"planner": "backward", "tube_region": "vessels"},
    "forward": {"planner": "forward", "tube_region": "vessels"},
    # The backward planner with the default share of one-arc shots before stop 14 (0.2 instead of
    # 0.5): the ablation was run against it and keeps that share, so each of them leaves out one
    # thing only.
    "backward_few_shots": {"planner": "backward", "pr_shot": 0.2, "tube_region": "vessels"},
    "backward_no_bias": {"planner": "backward", "pr_shot": 0.2, "pr_bias": 0.0, "tube_region": "vessels"},
    "backward_no_constraints": {"planner": "backward", "pr_shot": 0.2, "geometric_constraints": False,
                                "tube_region": "vessels"},
    "backward_no_aim": {"planner": "backward", "aim_tubes": False, "tube_region": "vessels"},
    # The cohort issue's thinner robot (a 4 mm bronchoscope, which enters lobar and segmental
    # bronchi, and a 150 mm needle) under the lobe rule: run on a workspace whose reach stage had
    # the same robot (configs/med-mpd-p5-thin.yaml), left out of default runs.
    "backward_thin": {"planner": "backward", "robot.bronchoscope_diameter_mm": 4.0, "robot.needle_max_length_mm": 150.0},
    # backward_vessels stopping at its first plan: success and time to first plan in a fraction of
    # the time (a miss still takes the whole limit), for comparing two builds or two reach stages
    # (the bronchoscope's bend) on the same targets; left out of default runs.
    "backward_vessels_first": {"planner": "backward", "tube_region": "vessels", "first_only": True},
    # backward_vessels with the risk weighted by each plan's robustness margin (planner.cost
    # margin), against backward_vessels: do its plans have larger margins? Left out of default runs.
    "backward_vessels_margin": {"planner": "backward", "tube_region": "vessels", "cost": "margin"},
    # The backward planner with each plan it keeps polished by the local optimisation
    # (planner.local_optimisation), against the anytime search alone in the same time. Left out
    # of default runs.
    "backward_local": {"planner": "backward", "local_optimisation": True},
    # The robust-by-default issue: the risk cost (the paper's) against robust (the least risk among
    # plans whose margin reaches planner.min_margin_mm and min_margin_deg), each named explicitly so
    # that the comparison holds whatever the default. Left out of default runs.
    "backward_risk": {"planner": "backward", "cost": "risk"},
    "backward_robust": {"planner": "backward", "cost": "robust"},
    # The sweep of the robust cost's declared margin (planner.min_margin_mm, the degrees kept at 3):
    # how much risk each millimetre costs. Left out of default runs.
    "backward_robust_m2": {"planner": "backward", "cost": "robust", "min_margin_mm": 2.0},
    "backward_robust_m1": {"planner": "backward", "cost": "robust", "min_margin_mm": 1.0},
}
# What each variant is compared with (the backward planner unless named here): each with the
# variant that differs from it in one thing, under the same tube rule.
REFERENCE = {"backward_vessels": "backward", "forward": "backward_vessels", "backward_few_shots": "backward_vessels",
             "backward_no_bias": "backward_few_shots", "backward_no_constraints": "backward_few_shots",
             "backward_no_aim": "backward_few_shots", "backward_vessels_margin": "backward_vessels",
             "backward_local": "backward", "backward_robust": "backward_risk",
             "backward_robust_m2": "backward_risk", "backward_robust_m1": "backward_risk"}
PROBES = {"backward_thin", "backward_vessels_first", "backward_vessels_margin", "backward_local", "backward_risk",
          "backward_robust", "backward_robust_m2", "backward_robust_m1"}  # variants a default run leaves out
RUN_FIELDS = ["variant", "seed", "target", "region", "status", "found", "time_to_first_plan_s", "cost",
              "planning_time_s", "history", "reason"]


def die(msg, code=2):
    print(f"experiments.py: {msg}", file=sys.stderr)
    sys.exit(code)


def read_csv(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def write_csv_atomic(path, rows, fields):
    tmp = path.with_name(f".tmp-{os.getpid()}-{path.name}")
    with open(tmp, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=fields)
        w.writeheader()
        for r in rows:
            w.writerow({k: r.get(k, "") for k in fields})
    os.replace(tmp, path)


def write_text_atomic(path, text):
    tmp = path.with_name(f".tmp-{os.getpid()}-{path.name}")
    tmp.write_text(text)
    os.replace(tmp, path)


class Runner:
    def __init__(self, args):
        self.args = args
        self.bin = Path(args.bin).resolve()
        self.ws = Path(args.workspace).resolve()
        self.out = (Path(args.out) / args.name).resolve()
        self.variants = [v.strip() for v in args.variants.split(",") if v.strip()]
        for v in self.variants:
            if v not in VARIANTS:
                die(f"--variants: unknown variant '{v}' (known: {', '.join(VARIANTS)})")
        for sub in ("segmentation/lungs.nii.gz", "reach/reach.json", "skeleton/airway_tree.json"):
            if not (self.ws / sub).exists():
                die(f"--workspace {self.ws}: no {sub}; run 'lungplan run CONFIG --until reach' first", 3)
        for tool in ("lungplan-plan", "lungplan-verify", "lungplan-bench"):
            if not (self.bin / tool).exists():
                die(f"--bin {self.bin}: no {tool}; build first (scripts/setup)", 3)
        self.out.mkdir(parents=True, exist_ok=True)
        self.runs_path = self.out / "runs.csv"
        self.rows = {}
        if self.runs_path.exists():
            for r in read_csv(self.runs_path):
                self.rows[(r["variant"], int(r["seed"]), r["target"])] = r
        redo = [v.strip() for v in args.redo.split(",") if v.strip()]
        for v in redo:
            if v not in VARIANTS:
                die(f"--redo: unknown variant '{v}' (known: {', '.join(VARIANTS)})")
        if redo and not args.report_only:
            # After a change to a planner: forget its runs, kept plans and the last chunk's files.
            self.rows = {k: r for k, r in self.rows.items() if k[0] not in redo}
            for v in redo:
                shutil.rmtree(self.out / "plans" / v, ignore_errors=True)
                shutil.rmtree(self.out / "work" / v / "plans", ignore_errors=True)
            write_csv_atomic(self.runs_path, list(self.rows.values()), RUN_FIELDS)

    # ---- targets ------------------------------------------------------------------------------
    def targets(self):
        path = self.out / "targets.csv"
        if not path.exists():
            cmd = [str(self.bin / "lungplan-bench"), "targets", str(self.ws), "--count", str(self.args.targets),
                   "--seed", str(self.args.target_seed), "--margin", str(self.args.margin), "--out", str(path)]
            subprocess.run(cmd, check=True)
        t = read_csv(path)
        if len(t) < self.args.targets:
            print(f"experiments.py: only {len(t)} targets could be placed", file=sys.stderr)
        return t

    # ---- running ------------------------------------------------------------------------------
    def variant_ws(self, variant):
        """A workspace per variant whose upstream stages are links to the source workspace's."""
        w = self.out / "work" / variant
        w.mkdir(parents=True, exist_ok=True)
        for sub in ("segmentation", "skeleton", "reach"):
            link = w / sub
            if not link.exists():
                link.symlink_to(self.ws / sub, target_is_directory=True)
        settings = VARIANTS[variant]
        cfg = {"workspace": ".", "threads": self.args.threads,
               "planner": {"time_limit": self.args.time_limit, **{k: v for k, v in settings.items() if "." not in k}}}
        lines = ["# written by bench/experiments.py", f"workspace: {cfg['workspace']}", f"threads: {cfg['threads']}",
                 "planner:"]
        for k, v in cfg["planner"].items():
            lines.append(f"  {k}: {str(v).lower() if isinstance(v, bool) else v}")
        # Keys of other sections (robot.*: a variant of the robot, whose workspace's reach stage was
        # run with the same numbers).
        for section in sorted({k.split(".")[0] for k in settings if "." in k}):
            lines.append(f"{section}:")
            for k, v in settings.items():
                if k.startswith(section + "."):
                    lines.append(f"  {k.split('.', 1)[1]}: {v}")
        write_text_atomic(w / "config.yaml", "\n".join(lines) + "\n")
        return w

    def harvest(self, variant, seed_hint=None):
        """Rows from the plan files in a variant's workspace (a finished or an interrupted chunk)."""
        plans = self.out / "work" / variant / "plans"
        if not plans.is_dir():
            return 0
        got = 0
        for f in sorted(plans.glob("*.json")):
            if f.name == "manifest.json":
                continue
            try:
                j = json.loads(f.read_text())
            except (OSError, json.JSONDecodeError):
                continue
            d = j.get("details", {})
            seed = int(d.get("seed", seed_hint if seed_hint is not None else -1))
            key = (variant, seed, j["id"])
            if key in self.rows or seed < 0:
                continue
            dest = self.out / "plans" / variant / f"s{seed}"
            dest.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(f, dest / f.name)
            found = j.get("status") == "found"
            hist = ";".join(f"{h['time_s']:.4f}:{h['cost']:.6g}" for h in j.get("history", []))
            self.rows[key] = {
                "variant": variant, "seed": seed, "target": j["id"], "region": d.get("region", ""),
                "status": j.get("status", ""), "found": int(found),
                "time_to_first_plan_s": j.get("time_to_first_plan_s", "") if found else "",
                "cost": j.get("cost", "") if found else "", "planning_time_s": j.get("planning_time_s", ""),
                "history": hist, "reason": str(d.get("reason", "")).replace("\n", " ")}
            got += 1
        if got:
            write_csv_atomic(self.runs_path, list(self.rows.values()), RUN_FIELDS)
        return got

    def run(self):
        targets = self.targets()
        seeds = list(range(1, self.args.repeats + 1))
        for v in self.variants:
            self.variant_ws(v)
            self.harvest(v)  # what an interrupted run left
        chunks = [targets[i:i + self.args.chunk] for i in range(0, len(targets), self.args.chunk)]
        total = len(targets) * len(seeds) * len(self.variants)
        started = time.time()
        done_before = sum(1 for k in self.rows if k[0] in self.variants and k[1] in seeds)
        for chunk in chunks:
            for seed in seeds:
                for v in self.variants:
                    todo = [t for t in chunk if (v, seed, t["id"]) not in self.rows]
                    if not todo:
                        continue
                    w = self.variant_ws(v)
                    tcsv = w / "chunk.csv"
                    write_csv_atomic(tcsv, todo, ["id", "x", "y", "z"])
                    cmd = [str(self.bin / "lungplan-plan"), "--config", str(w / "config.yaml"), "--targets", str(tcsv),
                           "--seed", str(seed)]
                    p = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
                    if p.returncode not in (0, 3, 4):
                        die(f"{' '.join(cmd)} failed ({p.returncode}):\n{p.stderr[-2000:]}", 1)
                    self.harvest(v, seed)
                    done = sum(1 for k in self.rows if k[0] in self.variants and k[1] in seeds)
                    rate = (time.time() - started) / max(1, done - done_before)
                    print(f"[experiments] {self.args.name}: {done}/{total} runs, about "
                          f"{rate * (total - done) / 60:.0f} min left", file=sys.stderr, flush=True)

    # ---- verification -------------------------------------------------------------------------
    def verify(self):
        # Each variant's plans in its own workspace (whose plan stage ran with the variant's robot,
        # which lungplan-verify holds the plans to), under the tube rule it was planned with
        # (lungplan-verify enforces lobe unless told otherwise).
        checked, invalid, summaries = 0, [], []
        for v in VARIANTS:
            rule = VARIANTS[v].get("tube_region", "lobe")
            files = sorted(str(p) for p in (self.out / "plans" / v).glob("s*/*.json"))
            found = [f for f in files if json.loads(Path(f).read_text()).get("status") == "found"]
            if not found:
                continue
            ws = self.out / "work" / v
            if not (ws / "plans" / "manifest.json").exists():
                ws = self.ws
            p = subprocess.run([str(self.bin / "lungplan-verify"), "--workspace", str(ws), "--tube-region", rule,
                                "-q", *found], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            invalid += [line for line in p.stdout.splitlines() if "INVALID" in line]
            if p.returncode not in (0, 1, 3):  # 1: an invalid plan, before lungplan-verify said 3
                die(f"lungplan-verify failed ({p.returncode}): {p.stderr[-2000:]}", 1)
            checked += len(found)
            if p.stdout.strip():
                summaries.append(f"{v} ({rule}): {p.stdout.strip().splitlines()[-1]}")
        return {"checked": checked, "invalid": len(invalid), "invalid_files": invalid, "summary": "; ".join(summaries)}


# ---- analysis ---------------------------------------------------------------------------------
def history(row):
    if not row["history"]:
        return []
    return [(float(a), float(b)) for a, b in (h.split(":") for h in row["history"].split(";"))]


def cost_at(hist, t):
    c = None
    for (ht, hc) in hist:
        if ht <= t:
            c = hc
    return c


def mean_or_none(xs):
    return statistics.fmean(xs) if xs else None


def fmt(x, digits=2):
    return "n/a" if x is None else f"{x:.{digits}f}"


def analyse(rows, variants, seeds, target_ids, time_limit):
    by = {}
    for r in rows:
        by[(r["variant"], int(r["seed"]), r["target"])] = r
    res = {"variants": {}, "time_limit_s": time_limit, "targets": len(target_ids), "seeds": seeds}
    complete = {v: all((v, s, t) in by for s in seeds for t in target_ids) for v in variants}
    for v in variants:
        solved_any = [t for t in target_ids if any(by.get((v, s, t), {}).get("found") in ("1", 1) for s in seeds)]
        per_seed = []  # None for a seed this variant was not run with
        for s in seeds:
            ran = any((v, s, t) in by for t in target_ids)
            per_seed.append(sum(1 for t in target_ids if by.get((v, s, t), {}).get("found") in ("1", 1)) if ran else None)
        ttf = [float(by[(v, s, t)]["time_to_first_plan_s"]) for s in seeds for t in target_ids
               if by.get((v, s, t), {}).get("found") in ("1", 1)]
        res["variants"][v] = {"complete": complete[v], "targets_with_a_plan": len(solved_any),
                              "solved_targets": solved_any, "successes_per_seed": per_seed,
                              "runs_found": len(ttf), "runs": sum(1 for s in seeds for t in target_ids if (v, s, t) in by),
                              "time_to_first_mean_s": mean_or_none(ttf),
                              "time_to_first_median_s": statistics.median(ttf) if ttf else None}

    def found(v, s, t):
        return by.get((v, s, t), {}).get("found") in ("1", 1)

    # Pairwise against the reference (the backward planner unless REFERENCE names another): time to
    # first plan on the runs both solved.
    res["pairs"] = {}
    for v in variants:
        ref = REFERENCE.get(v, "backward")
        if v == ref or ref not in variants:
            continue
        both = [(s, t) for s in seeds for t in target_ids if found(ref, s, t) and found(v, s, t)]
        tb = [float(by[(ref, s, t)]["time_to_first_plan_s"]) for s, t in both]
        to = [float(by[(v, s, t)]["time_to_first_plan_s"]) for s, t in both]
        sb = set(res["variants"][ref]["solved_targets"])
        so = set(res["variants"][v]["solved_targets"])
        res["pairs"][v] = {"reference": ref, "runs_both_solved": len(both),
                           "backward_mean_s": mean_or_none(tb), "other_mean_s": mean_or_none(to),
                           "backward_median_s": statistics.median(tb) if tb else None,
                           "other_median_s": statistics.median(to) if to else None,
                           "factor_mean": (mean_or_none(to) / mean_or_none(tb)) if tb and mean_or_none(tb) > 0 else None,
                           "backward_final_cost_mean": mean_or_none([float(by[(ref, s, t)]["cost"]) for s, t in both]),
                           "other_final_cost_mean": mean_or_none([float(by[(v, s, t)]["cost"]) for s, t in both]),
                           "solved_only_by_other": sorted(so - sb), "solved_only_by_backward": sorted(sb - so)}
    # Average cost over time (Fig. 8b) on the runs whose target every variant solved with the same
    # seed, from the moment each run has a plan.
    grid = [time_limit * i / 100 for i in range(1, 101)]
    common = [(s, t) for s in seeds for t in target_ids if all(found(v, s, t) for v in variants)]
    res["cost_common_runs"] = len(common)
    cost_curves = {}
    for v in variants:
        curve = []
        for tt in grid:
            vals = [c for c in (cost_at(history(by[(v, s, t)]), tt) for s, t in common) if c is not None]
            curve.append((mean_or_none(vals), len(vals)))
        cost_curves[v] = curve
        finals = [float(by[(v, s, t)]["cost"]) for s, t in common]
        first = [history(by[(v, s, t)])[0][1] for s, t in common if history(by[(v, s, t)])]
        res["variants"][v]["common_first_cost_mean"] = mean_or_none(first)
        res["variants"][v]["common_final_cost_mean"] = mean_or_none(finals)
    # Success over time, per seed.
    succ = {}
    for v in variants:
        per = []
        for s in seeds:
            if not any((v, s, t) in by for t in target_ids):
                continue  # not run with this seed
            times = sorted(float(by[(v, s, t)]["time_to_first_plan_s"]) for t in target_ids if found(v, s, t))
            per.append([sum(1 for x in times if x <= tt) / max(1, len(target_ids)) for tt in grid])
        succ[v] = per
    return res, grid, succ, cost_curves


def plots(out, name, grid, succ, cost_curves, variants):
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("experiments.py: matplotlib missing (apt-get install python3-matplotlib): no plots", file=sys.stderr)
        return []
    colours = {"backward": "tab:blue", "forward": "tab:red", "backward_no_bias": "tab:orange",
               "backward_no_constraints": "tab:green", "backward_no_aim": "tab:purple",
               "backward_few_shots": "tab:brown", "backward_vessels": "tab:cyan", "backward_thin": "tab:olive"}
    fig, ax = plt.subplots(figsize=(6, 4))
    for v in variants:
        per = succ[v]
        if not per:
            continue  # a variant this patient was not run with
        mean = [statistics.fmean(c[i] for c in per) * 100 for i in range(len(grid))]
        lo = [min(c[i] for c in per) * 100 for i in range(len(grid))]
        hi = [max(c[i] for c in per) * 100 for i in range(len(grid))]
        # The backward planner on top, thicker, since an ablation can coincide with it.
        ax.plot(grid, mean, label=v, color=colours.get(v), linewidth=2.5 if v == "backward" else 1.5,
                zorder=3 if v == "backward" else 2)
        ax.fill_between(grid, lo, hi, color=colours.get(v), alpha=0.2, linewidth=0)
    ax.set_xlabel("planning time (s)")
    ax.set_ylabel("targets with a plan (%)")
    ax.set_title(f"{name}: success over time (band: min-max over seeds)")
    ax.set_ylim(0, 100)
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    f1 = out / "success_over_time.png"
    fig.savefig(f1, dpi=120)
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(6, 4))
    for v in variants:
        # Only where every common run has a plan, so the mean is over the same runs throughout.
        full = max((n for c, n in cost_curves[v]), default=0)
        xs = [g for g, (c, n) in zip(grid, cost_curves[v]) if c is not None and n == full]
        ys = [c for c, n in cost_curves[v] if c is not None and n == full]
        if xs:
            ax.plot(xs, ys, label=v, color=colours.get(v), linewidth=2.5 if v == "backward" else 1.5,
                    zorder=3 if v == "backward" else 2)
    ax.set_xlabel("planning time (s)")
    if not ax.lines:
        ax.text(0.5, 0.5, "no target solved by every variant", ha="center", transform=ax.transAxes)
    ax.set_ylabel("mean plan cost")
    ax.set_title(f"{name}: average cost over time (targets all variants solved)")
    ax.grid(alpha=0.3)
    if ax.lines:
        ax.legend()
    fig.tight_layout()
    f2 = out / "cost_over_time.png"
    fig.savefig(f2, dpi=120)
    plt.close(fig)
    return [f1.name, f2.name]


def ompl_logs(out, name, rows, variants, seeds, target_ids, time_limit):
    """One OMPL benchmark log per target: each variant a planner, each seed a run."""
    d = out / "ompl"
    d.mkdir(exist_ok=True)
    status = "status|Unknown status|Invalid start|Invalid goal|Unrecognized goal type|Timeout|" \
             "Approximate solution|Exact solution|Crash|Abort"
    by = {(r["variant"], int(r["seed"]), r["target"]): r for r in rows}
    for t in target_ids:
        lines = ["OMPL version 1.5.2", f"Experiment {name}-{t}", "1 experiment properties", f"target = {t}",
                 f"Running on {socket.gethostname()}", f"Starting at {time.strftime('%Y-%m-%dT%H:%M:%S')}",
                 "<<<|", f"lungplan bench/experiments.py, target {t}", "|>>>", "<<<|", "|>>>",
                 f"{seeds[0]} is the random seed", f"{time_limit} seconds per run", "0 MB per run",
                 f"{len(seeds)} runs per planner", "0 seconds spent to collect the data", "1 enum type", status,
                 f"{len(variants)} planners"]
        for v in variants:
            lines += [f"lungplan_{v}", "0 common properties", "5 properties for each run", "best cost REAL",
                      "solved BOOLEAN", "status ENUM", "time REAL", "time to first plan REAL"]
            runs = [by[(v, s, t)] for s in seeds if (v, s, t) in by]
            lines.append(f"{len(runs)} runs")
            for r in runs:
                ok = r["found"] in ("1", 1)
                lines.append(f"{r['cost'] if ok else ''}; {1 if ok else 0}; {6 if ok else 4}; "
                             f"{r['planning_time_s']}; {r['time_to_first_plan_s'] if ok else ''}; ")
            lines += ["2 progress properties for each run", "best cost REAL", "time REAL", f"{len(runs)} runs"]
            for r in runs:
                lines.append("".join(f"{c},{tt},;" for tt, c in history(r)))
            lines.append(".")
        write_text_atomic(d / f"{t}.log", "\n".join(lines) + "\n")


def backward_misses(ws, out_dir, rows, seeds, target_ids, targets):
    """The targets no seed of the backward planner solved, with the reason and the distance to B."""
    if "backward" not in {r["variant"] for r in rows}:
        return []
    reach = json.loads((ws / "reach" / "reach.json").read_text())
    axes = [(np.array(c["start"], float), np.array(c["direction"], float), float(c["length_mm"])) for c in reach["B"]]
    by = {(r["variant"], int(r["seed"]), r["target"]): r for r in rows}
    out = []
    for t in target_ids:
        runs = [by[("backward", s, t)] for s in seeds if ("backward", s, t) in by]
        if not runs or any(r["found"] in ("1", 1) for r in runs):
            continue
        files = [out_dir / "plans" / "backward" / f"s{r['seed']}" / f"{t}.json" for r in runs]
        plans = [json.loads(f.read_text()) if f.exists() else {} for f in files]
        robot = plans[0].get("robot", {})
        p = np.array([float(targets[t]["x"]), float(targets[t]["y"]), float(targets[t]["z"])])
        d = min(np.linalg.norm(p - (a + np.clip(np.dot(p - a, u), 0.0, n) * u)) for a, u, n in axes) if axes else float("nan")
        reason = runs[0]["reason"] or runs[0]["status"]
        # Candidates the verifier rejected, over every seed (the reason quotes the first seed's run).
        rejected, violation = 0, ""
        for plan in plans:
            dp = plan.get("details", {})
            rejected += dp.get("counters", {}).get("plans_failing_verification", 0)
            violation = violation or dp.get("last_violation", "")
        if rejected and "failed verification" not in reason:
            reason += f"; over the {len(runs)} seeds, {rejected} plan(s) that reached B failed verification ({violation})"
        out.append({"target": t, "region": runs[0]["region"], "b_mm": d, "reason": reason,
                    "needle_mm": float(robot.get("needle_max_length_mm", float("nan"))),
                    "tube_mm": float(robot.get("tube_max_length_mm", float("nan")))})
    return out


def report(runner):
    args = runner.args
    out = runner.out
    targets = read_csv(out / "targets.csv")
    target_ids = [t["id"] for t in targets]
    seeds = list(range(1, args.repeats + 1))
    variants = runner.variants
    rows = [r for r in runner.rows.values() if r["variant"] in variants and int(r["seed"]) in seeds]
    res, grid, succ, cost_curves = analyse(rows, variants, seeds, target_ids, args.time_limit)
    res["verification"] = runner.verify()
    res["workspace"] = str(runner.ws)
    res["settings"] = {"time_limit_s": args.time_limit, "threads": args.threads, "repeats": args.repeats,
                       "margin_mm": args.margin, "target_seed": args.target_seed}
    write_text_atomic(out / "summary.json", json.dumps(res, indent=2) + "\n")
    pngs = plots(out, args.name, grid, succ, cost_curves, variants)
    ompl_logs(out, args.name, rows, variants, seeds, target_ids, args.time_limit)
    regions = {}
    for t in targets:
        regions[t.get("region", "")] = regions.get(t.get("region", ""), 0) + 1
    # The success goal's two denominators (issue 19): every random target, and the targets that
    # some run of some variant here solved (the others may have no plan at all).
    solvable = sorted({t for v in variants for t in res["variants"][v]["solved_targets"]}, key=target_ids.index)
    res["solvable_targets"] = solvable
    write_text_atomic(out / "summary.json", json.dumps(res, indent=2) + "\n")
    md = [f"# Planning experiments: {args.name}", "",
          f"Workspace `{runner.ws}`; {len(target_ids)} random targets ({args.margin} mm beyond the collision "
          f"distance; " + ", ".join(f"{n} in {k}" for k, n in sorted(regions.items())) + f"); {len(seeds)} seeds; "
          f"{args.time_limit} s per run; {args.threads} threads. Generated by `bench/experiments.py` on "
          f"{time.strftime('%Y-%m-%d')}.", "",
          f"Success is given over all {len(target_ids)} targets and over the {len(solvable)} that some run of some "
          "variant here solved (the solvable).", "",
          "| variant | runs | targets with a plan | successes per seed | of all (%) | of the solvable (%) | time to first plan, mean (s) | median (s) | first cost, mean | final cost, mean |",
          "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]

    def shares(per_seed, of):
        return ", ".join("-" if x is None else f"{100 * x / of:.0f}" for x in per_seed) if of else "-"

    for v in variants:
        r = res["variants"][v]
        per = r['successes_per_seed']
        md.append(f"| {v} | {r['runs']} | {r['targets_with_a_plan']} of {len(target_ids)} | "
                  f"{', '.join('-' if x is None else str(x) for x in per)} | {shares(per, len(target_ids))} | "
                  f"{shares(per, len(solvable))} | {fmt(r['time_to_first_mean_s'], 3)} | "
                  f"{fmt(r['time_to_first_median_s'], 3)} | {fmt(r['common_first_cost_mean'], 3)} | "
                  f"{fmt(r['common_final_cost_mean'], 3)} |")
    md += ["", "Against the backward planner (the ablation: against it with the shots it had before stop 14), on "
               "the runs (target and seed) both solved:", "",
           "| variant | against | runs both solved | reference mean (s) | variant mean (s) | factor (mean) | reference median (s) | variant median (s) | final cost, reference | final cost, variant | targets only the variant solved |",
           "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for v, p in res["pairs"].items():
        md.append(f"| {v} | {p['reference']} | {p['runs_both_solved']} | {fmt(p['backward_mean_s'], 3)} | {fmt(p['other_mean_s'], 3)} | "
                  f"{fmt(p['factor_mean'], 1)} | {fmt(p['backward_median_s'], 3)} | {fmt(p['other_median_s'], 3)} | "
                  f"{fmt(p['backward_final_cost_mean'], 3)} | {fmt(p['other_final_cost_mean'], 3)} | "
                  f"{', '.join(p['solved_only_by_other']) or 'none'} |")
    misses = backward_misses(runner.ws, out, rows, seeds, target_ids, {t["id"]: t for t in targets})
    if misses:
        lengths = "" if math.isnan(misses[0]["needle_mm"]) else (
            f" (needle at most {misses[0]['needle_mm']:.0f} mm, tube at most {misses[0]['tube_mm']:.0f} mm)")
        md += ["", "Targets the backward planner solved with no seed, with its reason (from the plan file) and the "
                   f"distance from the target to the nearest axis of B{lengths}:", "",
               "| target | region | nearest B axis (mm) | reason |", "| --- | --- | --- | --- |"]
        for m in misses:
            md.append(f"| {m['target']} | {m['region']} | {m['b_mm']:.0f} | {m['reason']} |")
    ver = res["verification"]
    md += ["", f"Verification: {ver['checked']} plans from every variant re-checked by `lungplan-verify`, "
               f"{ver['invalid']} invalid.", "",
           f"Costs (first, final, and over time) are averaged over the {res['cost_common_runs']} runs whose target "
           "every variant solved with the same seed; the cost curve starts once every one of them has a plan.", ""]
    for p in pngs:
        md.append(f"![{p}]({p})")
        md.append("")
    md += ["Raw data: `runs.csv` (one row per variant, seed and target, with the cost history), `summary.json`, "
           "`plans/`, and OMPL benchmark logs in `ompl/` (`ompl_benchmark_statistics ompl/*.log`)."]
    write_text_atomic(out / "report.md", "\n".join(md) + "\n")
    print(f"experiments.py: report in {out / 'report.md'}", file=sys.stderr)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--workspace", required=True, help="workspace prepared by 'lungplan run CONFIG --until reach'")
    ap.add_argument("--name", required=True, help="results go to OUT/NAME")
    ap.add_argument("--out", default="bench/results", help="results folder (default bench/results)")
    ap.add_argument("--bin", default="build/bin", help="lungplan executables (default build/bin)")
    ap.add_argument("--targets", type=int, default=60, help="random targets (default 60)")
    ap.add_argument("--target-seed", type=int, default=1, help="seed for placing the targets")
    ap.add_argument("--margin", type=float, default=1.0, help="mm beyond the collision distance (default 1)")
    ap.add_argument("--repeats", type=int, default=3, help="seeds per target (default 3)")
    ap.add_argument("--time-limit", type=float, default=10.0, help="s per run (default 10)")
    ap.add_argument("--threads", type=int, default=2, help="planner threads (default 2)")
    ap.add_argument("--chunk", type=int, default=5, help="targets per planner call (default 5)")
    ap.add_argument("--variants", default=",".join(v for v in VARIANTS if v not in PROBES),
                    help="comma-separated (default: all of " + ", ".join(v for v in VARIANTS if v not in PROBES) + ")")
    ap.add_argument("--report-only", action="store_true", help="only redo the analysis from runs.csv")
    ap.add_argument("--redo", default="", help="comma-separated variants whose earlier runs are dropped and run again "
                    "(after a change to the planner)")
    args = ap.parse_args()
    if args.targets < 1 or args.repeats < 1 or args.time_limit <= 0 or args.chunk < 1:
        die("--targets, --repeats, --chunk must be at least 1 and --time-limit positive")
    runner = Runner(args)
    if not args.report_only:
        runner.run()
    report(runner)


if __name__ == "__main__":
    main()
