#!/usr/bin/python3
"""lungplan's needle-only planner beside the UNC steerable-needle planner (Fu, Salzman and
Alterovitz: RRT and RCS), on the problem both solve: the needle alone from a Med-MPD start pose
to the lung's nodule (target.txt).

    /usr/bin/python3 bench/peer_unc.py [--data ../shared/data] [--seeds 3] [--radii 100,50]
        [--out bench/results/peer-unc]

The peer is built from ../shared/peers/unc-steerable-needle-planner (copied to $TMPDIR; PEER.md
says how) and given, per start pose, the obstacle voxels within 140 mm of the start: airway,
vessel and fissure voxels and the voxels just outside the lung (its boundary), the needle's
parameters (radius, 1 mm, 120 mm) and the start pose as a quaternion. Its collision rule is half
the needle's diameter plus half the voxel diagonal from every obstacle voxel centre, lungplan's
threshold too; both ignore obstacles within 3 mm of the start. The peer always runs its compiled
1 s; its first plan's time is the first of the solutions it prints. lungplan runs
`lungplan-plan --needle-only` with --time-limit 1 on a workspace of the same masks, one thread,
the same seeds, and every plan it writes is checked by lungplan-verify. The peer's plans are not
converted to plan files (it prints times and costs only unless told to save its paths).

Writes OUT/report.md and OUT/runs.json.
"""

import argparse
import json
import os
import re
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path

import nibabel as nib
import numpy as np
from scipy import ndimage

PATIENTS = ("Patient1", "Patient5")
MASKS = {"airways": "bronchialTree", "vessels": "vessels", "lung": "pleuralBoundary", "fissures": "fissures"}
OBSTACLE_REACH_MM = 140.0
NEEDLE_DIAMETER_MM, NEEDLE_LENGTH_MM, ANGLE_LIMIT_DEG = 1.0, 120.0, 90.0
RESULT_LINE = re.compile(r"^\s*([0-9.eE+-]+),\s*([0-9.eE+-]+)\s*$")


def die(msg, code=2):
    print(f"peer_unc.py: {msg}", file=sys.stderr)
    sys.exit(code)


def run(cmd, cwd=None, timeout=600):
    return subprocess.run(cmd, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, timeout=timeout)


def build_peer(src, tmp):
    peer = tmp / "unc-steerable-needle-planner"
    if not (peer / "build/app/rrt").exists() and not (peer / "build/rrt").exists():
        shutil.rmtree(peer, ignore_errors=True)
        shutil.copytree(src, peer)
        for cmd in (["cmake", "-S", ".", "-B", "build", "-DCMAKE_BUILD_TYPE=Release"],
                    ["cmake", "--build", "build", "-j2", "--target", "rrt", "rcs"]):
            p = run(cmd, cwd=peer, timeout=3600)
            if p.returncode != 0:
                die(f"building the peer failed: {' '.join(cmd)}\n{p.stderr[-1500:]}", 1)
    exe = {}
    for name in ("rrt", "rcs"):
        found = [f for f in (peer / "build").rglob(name) if f.is_file() and os.access(f, os.X_OK)]
        if not found:
            die(f"the peer's build has no {name}", 1)
        exe[name] = found[0]
    return peer, exe


def quaternion(r):
    """(w, x, y, z) of a rotation matrix."""
    w = np.sqrt(max(0.0, 1 + r[0, 0] + r[1, 1] + r[2, 2])) / 2
    x = np.sqrt(max(0.0, 1 + r[0, 0] - r[1, 1] - r[2, 2])) / 2
    y = np.sqrt(max(0.0, 1 - r[0, 0] + r[1, 1] - r[2, 2])) / 2
    z = np.sqrt(max(0.0, 1 - r[0, 0] - r[1, 1] + r[2, 2])) / 2
    x = np.copysign(x, r[2, 1] - r[1, 2])
    y = np.copysign(y, r[0, 2] - r[2, 0])
    z = np.copysign(z, r[1, 0] - r[0, 1])
    return w, x, y, z


class Patient:
    def __init__(self, folder):
        self.folder = folder
        ref = nib.load(str(folder / "pleuralBoundary.nii.gz"))
        self.affine = ref.affine
        lung = np.asarray(ref.dataobj) > 0
        obstacle = ndimage.binary_dilation(lung) & ~lung
        for name in ("bronchialTree", "vessels", "fissures"):
            obstacle |= np.asarray(nib.load(str(folder / f"{name}.nii.gz")).dataobj) > 0
        self.obstacle_ijk = np.argwhere(obstacle)
        self.obstacle_ras = nib.affines.apply_affine(self.affine, self.obstacle_ijk)
        self.shape = lung.shape
        self.target = np.loadtxt(folder / "target.txt").reshape(3)

    def write_peer_inputs(self, inputs, start, radius):
        inputs.mkdir(parents=True, exist_ok=True)
        near = np.linalg.norm(self.obstacle_ras - start[:3, 3], axis=1) <= OBSTACLE_REACH_MM
        with open(inputs / "obstacles.txt", "w") as f:
            for row in self.affine:
                f.write(" ".join(f"{v:.10g}" for v in row) + "\n")
            f.write(" ".join(str(n) for n in self.shape) + "\n")
            np.savetxt(f, self.obstacle_ijk[near], fmt="%d")
        (inputs / "needle_parameters.txt").write_text(
            f"{radius} {NEEDLE_DIAMETER_MM} {NEEDLE_LENGTH_MM} {ANGLE_LIMIT_DEG}\n")
        w, x, y, z = quaternion(start[:3, :3])
        p, t = start[:3, 3], self.target
        (inputs / "start_and_goal_poses.txt").write_text(
            f"{p[0]:.6f} {p[1]:.6f} {p[2]:.6f} {w:.9f} {x:.9f} {y:.9f} {z:.9f}\n"
            f"{t[0]:.6f} {t[1]:.6f} {t[2]:.6f} 1 0 0 0\n")


def peer_run(exe, peer, seed):
    t = time.perf_counter()
    p = run([str(exe), "0", "0", str(seed)], cwd=peer / "build", timeout=120)
    wall = time.perf_counter() - t
    sols = [(float(m.group(1)), float(m.group(2))) for m in map(RESULT_LINE.match, p.stdout.splitlines()) if m]
    sols = [s for s in sols if s[0] >= 0]
    out = {"exit": p.returncode, "wall_s": wall, "found": bool(sols) and sols[0][0] <= 1.0,
           "first_s": sols[0][0] if sols else None, "final_length_mm": min(c for _, c in sols) if sols else None}
    if p.returncode != 0:
        out["reason"] = (p.stderr.strip().splitlines() or ["?"])[-1][:200]
    return out


def lungplan_run(bin_dir, cfg, start_file, target, seed, ws):
    cmd = [str(bin_dir / "lungplan-plan"), "--config", str(cfg), "--needle-only", "--start-pose", str(start_file),
           "--frame", "RAS", f"--target={target[0]},{target[1]},{target[2]}", "--time-limit", "1", "--threads", "1",
           "--seed", str(seed)]
    p = run(cmd, timeout=300)
    plan_file = ws / "plans/point1.json"
    plan = json.loads(plan_file.read_text()) if plan_file.exists() else {}
    out = {"exit": p.returncode, "found": plan.get("status") == "found",
           "first_s": plan.get("time_to_first_plan_s"),
           "final_length_mm": plan.get("lengths_mm", {}).get("needle"),
           "miss": plan.get("details", {}).get("miss")}
    if out["found"]:
        v = run([str(bin_dir / "lungplan-verify"), "--workspace", str(ws), str(plan_file)])
        out["verified"] = v.returncode == 0
    bound = plan.get("details", {}).get("reach_bound", {})
    out["radius_that_reaches_mm"] = bound.get("largest_radius_that_reaches_mm")
    return out


def summary(runs):
    firsts = [r["first_s"] for r in runs if r["found"]]
    lengths = [r["final_length_mm"] for r in runs if r["found"] and r["final_length_mm"] is not None]
    return {"runs": len(runs), "found": sum(r["found"] for r in runs),
            "median_first_s": statistics.median(firsts) if firsts else None,
            "mean_first_s": statistics.mean(firsts) if firsts else None,
            "median_length_mm": statistics.median(lengths) if lengths else None}


def fmt(v, digits=3):
    return "-" if v is None else f"{v:.{digits}f}"


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", default=os.environ.get("LUNGPLAN_DATA", "../shared/data"))
    ap.add_argument("--peer", default=None, help="the peer's source (default DATA/../peers/unc-steerable-needle-planner)")
    ap.add_argument("--bin", default="build/bin")
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--radii", default="100,50")
    ap.add_argument("--patients", default=",".join(PATIENTS), help="Med-MPD patients (default both)")
    ap.add_argument("--out", default="bench/results/peer-unc")
    a = ap.parse_args()
    data = Path(a.data).resolve()
    src = Path(a.peer).resolve() if a.peer else data.parent / "peers/unc-steerable-needle-planner"
    if not src.exists():
        die(f"no peer at {src}", 3)
    bin_dir = Path(a.bin).resolve()
    if not (bin_dir / "lungplan-plan").exists():
        die(f"--bin {a.bin}: no lungplan-plan; build first", 3)
    radii = [float(r) for r in a.radii.split(",")]
    tmp = Path(os.environ.get("TMPDIR", "/tmp")) / "lungplan-peer-unc"
    tmp.mkdir(parents=True, exist_ok=True)
    peer, exe = build_peer(src, tmp)
    (peer / "data/output").mkdir(parents=True, exist_ok=True)
    shutil.copy(src / "data/input/costs.txt", peer / "data/input/costs.txt")
    rows = []
    for name in a.patients.split(","):
        folder = data / "med-mpd" / name
        if not folder.exists():
            die(f"--data {data}: no med-mpd/{name}", 3)
        patient = Patient(folder)
        ws = tmp / f"ws-{name}"
        base = tmp / f"{name}.yaml"
        base.write_text(f"workspace: {ws}\ninput:\n  masks:\n" +
                        "".join(f"    {k}: {folder / (v + '.nii.gz')}\n" for k, v in MASKS.items()))
        p = run([str(bin_dir / "lungplan"), "run", str(base), "--until", "reach", "-q"], timeout=1800)
        if p.returncode != 0:
            die(f"lungplan run {base} failed: {p.stderr[-1500:]}", 1)
        for radius in radii:
            cfg = tmp / f"{name}-r{radius:g}.yaml"  # the workspace alone, with this needle
            # Path length, the peer's cost, as lungplan's cost too.
            cfg.write_text(f"workspace: {ws}\nrobot:\n  needle_min_radius_mm: {radius}\n"
                           f"  needle_diameter_mm: {NEEDLE_DIAMETER_MM}\n  needle_max_length_mm: {NEEDLE_LENGTH_MM}\n"
                           "planner:\n  cost: length\n")
            for k in range(1, 6):
                start_file = folder / f"start{k}.txt"
                start = np.loadtxt(start_file)
                patient.write_peer_inputs(peer / "data/input", start, radius)
                row = {"patient": name, "start": k, "radius_mm": radius, "runs": {}}
                for seed in range(1, a.seeds + 1):
                    for planner in ("rrt", "rcs"):
                        row["runs"].setdefault(planner, []).append(peer_run(exe[planner], peer, seed))
                    row["runs"].setdefault("lungplan", []).append(
                        lungplan_run(bin_dir, cfg, start_file, patient.target, seed, ws))
                rows.append(row)
                s = {k2: summary(v) for k2, v in row["runs"].items()}
                print(f"[peer_unc] {name} start{k} r={radius:g}: " +
                      ", ".join(f"{k2} {v['found']}/{v['runs']} first {fmt(v['median_first_s'])} s"
                                for k2, v in s.items()), file=sys.stderr)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "runs.json").write_text(json.dumps(rows, indent=1) + "\n")
    md = [f"# lungplan --needle-only beside the UNC planner ({time.strftime('%Y-%m-%d %H:%M')}, "
          f"{os.cpu_count()} cores, one thread, seeds 1-{a.seeds}, 1 s)", "",
          "Problems: each Med-MPD start pose to the lung's target.txt. Success: a plan within 1 s. Times: to the "
          "first plan (lungplan: from the search's start; the peer: its first solution's time). Length: the best "
          "plan's needle length (mm).", "",
          "| patient | start | radius | RRT found | RRT median first (s) | RCS found | RCS median first (s) | "
          "lungplan found | lungplan median first (s) | lungplan verified | RRT / RCS / lungplan length | "
          "lungplan's radius that reaches |",
          "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    totals = {k: [] for k in ("rrt", "rcs", "lungplan")}
    for row in rows:
        s = {k: summary(v) for k, v in row["runs"].items()}
        for k in totals:
            totals[k] += row["runs"][k]
        lp = row["runs"]["lungplan"]
        verified = sum(r.get("verified", False) for r in lp)
        md.append(f"| {row['patient']} | {row['start']} | {row['radius_mm']:g} | {s['rrt']['found']}/{s['rrt']['runs']} "
                  f"| {fmt(s['rrt']['median_first_s'])} | {s['rcs']['found']}/{s['rcs']['runs']} | "
                  f"{fmt(s['rcs']['median_first_s'])} | {s['lungplan']['found']}/{s['lungplan']['runs']} | "
                  f"{fmt(s['lungplan']['median_first_s'])} | {verified}/{s['lungplan']['found']} | "
                  f"{fmt(s['rrt']['median_length_mm'], 1)} / {fmt(s['rcs']['median_length_mm'], 1)} / "
                  f"{fmt(s['lungplan']['median_length_mm'], 1)} | {fmt(lp[0].get('radius_that_reaches_mm'), 1)} |")
    md += ["", "| planner | runs | found | median first (s) | mean first (s) |", "| --- | --- | --- | --- | --- |"]
    for k, v in totals.items():
        s = summary(v)
        md.append(f"| {k} | {s['runs']} | {s['found']} | {fmt(s['median_first_s'], 4)} | {fmt(s['mean_first_s'], 4)} |")
    md += ["", "Generated by `bench/peer_unc.py`; every run in `runs.json`."]
    (out / "report.md").write_text("\n".join(md) + "\n")
    print(f"peer_unc.py: {out / 'report.md'}", file=sys.stderr)


if __name__ == "__main__":
    main()
