#!/usr/bin/python3
"""A small cohort through the real workflow (Snakemake, and Slurm with --slurm).

Local: two phantom scans (an atlas at 20 mm, the nodules) x two robot variants, seeded and
iteration-limited; checks that the second variant's workspaces took the first's stages before
reach, summary.csv (one row per scan x robot x target, the atlas's counts),
the atlas label map (NIfTI on the scan's grid, labels 0-4, painted where the targets are), the
PNGs and the report; a second run does nothing; a run killed (SIGKILL, the whole process group)
after some shards finished, then rerun, keeps the finished shards (same manifests) and gives the
same summary.

--slurm: the same cohort through `lungplan cohort --slurm` on scripts/slurm-local: the same
numbers as the local run, and every job accounted COMPLETED by Slurm (sacct -c).
Under the sanitizers (scripts/sanitize and scripts/tsan set LUNGPLAN_SANITIZED=1): the local run and
its outputs only; the second run and the killed run test Snakemake's bookkeeping, and take their
lungplan code through the same paths as the first run.
Exit 77: skipped (snakemake, or Slurm with --slurm, cannot be had here)."""
import argparse
import base64
import csv
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
COHORT = """output: out
scans:
  - id: ph3
    input: {phantom: {seed: 3, preset: small}}
    targets: {atlas: {spacing_mm: 20}}
  - id: ph4
    input: {phantom: {seed: 4, preset: small}}
    targets: {nodules: true}
robots:
  paper: {}
  thin: {bronchoscope_diameter_mm: 4, needle_max_length_mm: 150}
planner: {time_limit: 60, iteration_limit: 2000, first_only: true, seed: 1}
shard_size: 25
"""
TIMING = ("time_to_first_plan_s", "planning_time_s")
failures = []


def check(name, ok, detail=""):
    print(("ok   " if ok else "FAIL ") + name + ("" if ok else f": {detail}"), flush=True)
    if not ok:
        failures.append(name)


def cohort(bin_dir, cfg, *args, timeout=900):
    p = subprocess.run([str(bin_dir / "lungplan"), "cohort", str(cfg), *args], capture_output=True, text=True,
                       timeout=timeout)
    return p.returncode, p.stdout + p.stderr


def rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def untimed(path):
    return [{k: v for k, v in r.items() if k not in TIMING} for r in rows(path)]


def shard_manifests(out):
    return {str(m.relative_to(out)): m.read_text() for m in sorted(out.glob("*/*/cohort/shards/*/manifest.json"))}


def check_outputs(out):
    summary = rows(out / "summary.csv")
    targets = {s: rows(out / s / "targets" / "targets.csv") for s in ("ph3", "ph4")}
    expected = 2 * sum(len(t) for t in targets.values())
    check("summary.csv: one row per scan x robot x target", len(summary) == expected, f"{len(summary)} != {expected}")
    check("the nodules scan has the phantom's four nodules", len(targets["ph4"]) == 4, str(len(targets["ph4"])))
    check("the atlas has targets in both lungs",
          len({t["region_name"] for t in targets["ph3"]}) == 2 and len(targets["ph3"]) > 100, str(len(targets["ph3"])))
    found = {r: sum(1 for x in summary if x["robot"] == r and x["found"] == "1") for r in ("paper", "thin")}
    check("most atlas targets are reached, and the thin robot reaches more", found["thin"] > found["paper"] > 150,
          str(found))
    import nibabel
    import numpy as np
    for robot in ("paper", "thin"):
        d = out / "ph3" / robot / "cohort"
        atlas = json.loads((d / "atlas.json").read_text())
        lab = nibabel.load(str(d / "atlas.nii.gz"))
        lungs = nibabel.load(str(out / "ph3" / robot / "segmentation" / "lungs.nii.gz"))
        a = np.asarray(lab.dataobj)
        check(f"{robot}: the atlas lies on the scan's grid", a.shape == lungs.shape and
              np.allclose(lab.affine, lungs.affine, atol=1e-4), f"{a.shape} vs {lungs.shape}")
        check(f"{robot}: atlas labels are 0-5", set(np.unique(a)) <= {0, 1, 2, 3, 4, 5}, str(np.unique(a)))
        for name, v in atlas["per_region"].items():
            mine = [x for x in summary if x["scan"] == "ph3" and x["robot"] == robot and x["region"] == name]
            check(f"{robot} {name}: atlas.json counts the summary's rows",
                  v["targets"] == len(mine) and v.get("reached", 0) == sum(x["found"] == "1" for x in mine),
                  f"{v} vs {len(mine)}")
            check(f"{robot} {name}: a PNG", (d / v["png"]).stat().st_size > 1000)
        # Each reached target's voxel is painted 'reached' in the label map: 1 when its margin is
        # robust, 5 when it is fragile (results.csv's margin column).
        inv = np.linalg.inv(lab.affine)
        wrong, labels = 0, {1: 0, 5: 0}
        for x in summary:
            if x["scan"] == "ph3" and x["robot"] == robot and x["found"] == "1":
                ras = np.array([-float(x["x"]), -float(x["y"]), float(x["z"]), 1.0])
                i, j, k = np.rint(inv @ ras)[:3].astype(int)
                want = 1 if x["margin"] == "robust" else 5
                wrong += int(a[i, j, k] != want)
                labels[want] += 1
        check(f"{robot}: every reached target's voxel is labelled by its margin (robust 1, fragile 5)", wrong == 0,
              f"{wrong} not, of {labels}")
    # The stages before reach do not depend on the robot: the second variant's workspace took the
    # first's (the same manifests, finish times included), and ran a reach of its own.
    def manifest(scan, robot, stage):
        return (out / scan / robot / stage / "manifest.json").read_text()
    check("the thin robot's phantom, segmentation and skeleton are the paper robot's, not run again",
          all(manifest(s, "thin", st) == manifest(s, "paper", st)
              for s in ("ph3", "ph4") for st in ("phantom", "segmentation", "skeleton")))
    check("each robot has a reach of its own",
          all(manifest(s, "thin", "reach") != manifest(s, "paper", "reach") for s in ("ph3", "ph4")))
    report = (out / "report.md").read_text()
    check("report.md tabulates each scan and robot", "| ph3 | thin |" in report and "thin adds" in report)
    check("plots and the OMPL log", (out / "plots/ph3/success_over_time.png").exists() and
          (out / "plots/ph3/time_to_first_plan.png").stat().st_size > 5000 and
          "plots/ph3/time_to_first_plan.png" in report and
          (out / "ompl/ph3.log").read_text().count("lungplan_") == 2)


def local(bin_dir, work):
    cfg = work / "local" / "cohort.yaml"
    cfg.parent.mkdir(parents=True)
    cfg.write_text(COHORT)
    code, log = cohort(bin_dir, cfg, "--jobs", "2")
    check("local cohort: exit 0", code == 0, log[-2000:])
    if code != 0:
        return None
    out = cfg.parent / "out"
    check_outputs(out)
    if os.environ.get("LUNGPLAN_SANITIZED") == "1":
        return None
    before = shard_manifests(out)
    code, log = cohort(bin_dir, cfg, "--jobs", "2")
    check("a second run: nothing to do", code == 0 and "Nothing to be done" in log, log[-800:])
    check("a second run: the shards untouched", shard_manifests(out) == before)
    return out


def killed(bin_dir, work, reference):
    cfg = work / "killed" / "cohort.yaml"
    cfg.parent.mkdir(parents=True)
    cfg.write_text(COHORT)
    out = cfg.parent / "out"
    p = subprocess.Popen([str(bin_dir / "lungplan"), "cohort", str(cfg), "--jobs", "2"], stdout=subprocess.DEVNULL,
                         stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.time() + 600
    while time.time() < deadline and p.poll() is None and len(shard_manifests(out)) < 4:
        time.sleep(0.05)
    os.killpg(p.pid, signal.SIGKILL)
    p.wait()
    time.sleep(0.5)
    raw = shard_manifests(out)
    done = dict(raw)
    # A shard whose job was killed after lungplan-plan finished but before Snakemake recorded it
    # is redone (Snakemake marks it incomplete): correctly, and not a kept one.
    for marker in (out / ".snakemake" / "incomplete").glob("*"):
        done.pop(base64.urlsafe_b64decode(marker.name).decode(), None)
    total = len(rows(reference / "ph3/targets/targets.csv"))
    check("killed after some shards and before the end", 4 <= len(raw) and not (out / "summary.csv").exists(),
          f"{len(raw)} shards done")
    code, log = cohort(bin_dir, cfg, "--jobs", "2")
    check("the rerun: exit 0", code == 0, log[-2000:])
    after = shard_manifests(out)
    check("the rerun kept every finished shard", all(after.get(k) == v for k, v in done.items()),
          str([k for k, v in done.items() if after.get(k) != v][:3]))
    redone = [k for k, v in after.items() if raw.get(k) != v]
    check("the rerun planned only the shards without a finished job", log.count("rule plan_shard:") == len(redone)
          and len(redone) <= len(after) - len(done), f"{log.count('rule plan_shard:')} planned, {len(redone)} "
          f"shard manifests new, {len(after) - len(done)} unfinished; {total} targets")
    check("the rerun gives the uninterrupted run's summary",
          untimed(out / "summary.csv") == untimed(reference / "summary.csv"))


def slurm(bin_dir, work, reference):
    env = dict(os.environ, LUNGPLAN_SLURM_DIR=str(work / "cluster"))
    start = subprocess.run([str(ROOT / "scripts/slurm-local"), "start"], env=env, capture_output=True, text=True)
    if start.returncode != 0:
        print("SKIP: scripts/slurm-local could not start a cluster:\n" + start.stderr[-1000:])
        sys.exit(77)
    try:
        conf = subprocess.run([str(ROOT / "scripts/slurm-local"), "env"], env=env, capture_output=True, text=True)
        env["SLURM_CONF"] = conf.stdout.strip().split("=", 1)[1]
        cfg = work / "slurm" / "cohort.yaml"
        cfg.parent.mkdir(parents=True)
        cfg.write_text(COHORT)
        p = subprocess.run([str(bin_dir / "lungplan"), "cohort", str(cfg), "--slurm"], env=env, capture_output=True,
                           text=True, timeout=1500)
        check("cohort --slurm: exit 0", p.returncode == 0, (p.stdout + p.stderr)[-2000:])
        out = cfg.parent / "out"
        check("Slurm gives the local run's numbers", (out / "summary.csv").exists() and
              untimed(out / "summary.csv") == untimed(reference / "summary.csv"))
        acct = subprocess.run(["sacct", "-c", "-n", "-P", "-o", "JobID,JobName,State,ExitCode"], env=env,
                              capture_output=True, text=True).stdout.split()
        jobs = [j.split("|") for j in acct if "|lungplan-" in j]
        submitted = (p.stdout + p.stderr).count("Submitted job")
        check("sacct accounts every job", len(jobs) == submitted and submitted > 10, f"{len(jobs)} of {submitted}")
        check("every job COMPLETED 0:0", all(j[2] == "COMPLETED" and j[3] == "0:0" for j in jobs),
              str([j for j in jobs if j[2] != "COMPLETED"][:3]))
        check("each stage, shard and merge ran as a Slurm job",
              {j[1] for j in jobs} >= {"lungplan-segmentation", "lungplan-skeleton", "lungplan-reach",
                                       "lungplan-targets", "lungplan-plan_shard", "lungplan-atlas", "lungplan-report"},
              str({j[1] for j in jobs}))
    finally:
        subprocess.run([str(ROOT / "scripts/slurm-local"), "stop"], env=env, capture_output=True)


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--bin", required=True, type=Path)
    ap.add_argument("--work", required=True, type=Path)
    ap.add_argument("--slurm", action="store_true")
    args = ap.parse_args()
    if not shutil.which("snakemake"):
        print("SKIP: snakemake is not installed (scripts/setup installs Debian's)")
        sys.exit(77)
    if args.slurm and not shutil.which("slurmctld"):
        print("SKIP: Slurm is not installed (scripts/setup installs slurm-wlm and munge)")
        sys.exit(77)
    shutil.rmtree(args.work, ignore_errors=True)
    args.work.mkdir(parents=True)
    reference = local(args.bin.resolve(), args.work)
    if reference is not None:
        if args.slurm:
            slurm(args.bin.resolve(), args.work, reference)
        else:
            killed(args.bin.resolve(), args.work, reference)
    print(f"{len(failures)} failure(s)")
    sys.exit(1 if failures else 0)


if __name__ == "__main__":
    main()
