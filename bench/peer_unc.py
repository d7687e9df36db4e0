#!/usr/bin/python3
"""lungplan's needle-only planner beside the UNC steerable-needle planner (Fu, Salzman and
Alterovitz: RRT and RCS), on the problem both solve: the needle alone from a Med-MPD start pose to
a target within 1 mm (the peer's goal tolerance, given to lungplan as --goal-tolerance 1).

    /usr/bin/python3 bench/peer_unc.py [--data ../shared/data] [--radii 100,50]
        [--random-targets 1] [--seeds 2] [--peer-seeds 1] [--threads 1,2] [--budget 5]
        [--out bench/results/peer-unc]

Problems, per Med-MPD patient (1 and 5) and needle radius: every start pose to the nodule
(target.txt), and per start pose --random-targets random points that a needle of that radius and
120 mm reaches (an arc then a straight line, turning by at most 81 degrees, the peer's 90 less a
tenth), in the lungs and 1 mm beyond the collision distance from every obstacle voxel (seeded: the
same targets every run).

The peer is copied from ../shared/peers/unc-steerable-needle-planner to $TMPDIR, its compiled
time budget (`timeout`, include/problem_config.h) set to --budget seconds, and built (PEER.md says
how). Per start pose it gets the obstacle voxels within 140 mm of the start (airway, vessel and
fissure voxels and the voxels just outside the lung), the needle (radius, 1 mm, 120 mm, 90
degrees) and the start pose as a quaternion. Its collision rule is half the needle's diameter plus
half the voxel diagonal from every obstacle voxel centre, lungplan's and its verifier's too; both
ignore obstacles within 3 mm of the start. Each planner runs once for the whole budget; success
within 1 s and within the budget, and the path length at 1 s and at the end, come from the times
and costs of every plan it found (the peer prints them; lungplan's plan file keeps its history).
The peer prints its results before it frees its obstacle tree, which takes it longer than the
planning; it is stopped once its output is complete.

Every plan of both is checked by lungplan-verify: lungplan's plan files, and the peer's best path
(its *_interp.txt, poses 2 mm apart) converted to a needle-only plan file whose poses lie on the
circular arc between each two of the peer's, 0.25 mm apart.

Writes OUT/report.md and OUT/runs.json.
"""

import argparse
import json
import os
import re
import select
import shutil
import signal
import statistics
import subprocess
import sys
import time
from pathlib import Path

import nibabel as nib
import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree

PATIENTS = ("Patient1", "Patient5")
MASKS = {"airways": "bronchialTree", "vessels": "vessels", "lung": "pleuralBoundary", "fissures": "fissures"}
OBSTACLE_REACH_MM = 140.0
NEEDLE_DIAMETER_MM, NEEDLE_LENGTH_MM, ANGLE_LIMIT_DEG = 1.0, 120.0, 90.0
GOAL_TOLERANCE_MM = 1.0  # the peer's (cfg->goal_pos_tolerance in its apps)
TARGET_MARGIN_MM = 1.0
RESULT_LINE = re.compile(r"^\s*([0-9.eE+-]+),\s*([0-9.eE+-]+)\s*$")
NEED_RADIUS = re.compile(r"need rad to be ([0-9.eE+-]+)")


def die(msg, code=2):
    print(f"peer_unc.py: {msg}", file=sys.stderr)
    sys.exit(code)


def run(cmd, cwd=None, timeout=600):
    return subprocess.run(cmd, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, timeout=timeout)


def build_peer(src, tmp, budget_s):
    peer = tmp / f"unc-steerable-needle-planner-{budget_s:g}s"
    config = peer / "include/problem_config.h"
    built = (peer / "build").exists() and any((peer / "build").rglob("rcs"))
    if not built:
        shutil.rmtree(peer, ignore_errors=True)
        shutil.copytree(src, peer)
        text = config.read_text()
        if "SizeType timeout = 1000;" not in text:
            die(f"{config}: no 'SizeType timeout = 1000;' to set the time budget in", 1)
        config.write_text(text.replace("SizeType timeout = 1000;", f"SizeType timeout = {int(budget_s * 1000)};"))
        for cmd in (["cmake", "-S", ".", "-B", "build", "-DCMAKE_BUILD_TYPE=Release"],
                    ["cmake", "--build", "build", "-j2", "--target", "rrt", "rcs"]):
            p = run(cmd, cwd=peer, timeout=3600)
            if p.returncode != 0:
                die(f"building the peer failed: {' '.join(cmd)}\n{p.stderr[-1500:]}", 1)
    if f"timeout = {int(budget_s * 1000)};" not in config.read_text():
        die(f"{config} does not hold the budget of {budget_s:g} s", 1)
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


def z_axis(qx, qy, qz, qw):
    """The third column of the rotation of a unit quaternion."""
    return np.array([2 * (qx * qz + qw * qy), 2 * (qy * qz - qw * qx), 1 - 2 * (qx * qx + qy * qy)])


def arc_then_straight(start, x, radius):
    """Length and turn (radians) of the shortest needle of one arc and a straight line from the
    start pose (4x4, RAS) to x; None when x lies inside a turning circle or behind nothing."""
    s, t = start[:3, 3], start[:3, 2] / np.linalg.norm(start[:3, 2])
    v = x - s
    a = v @ t
    h = np.linalg.norm(v - a * t)
    d = np.hypot(a, h - radius)
    if d <= radius:
        return None
    beta = np.arctan2(h - radius, a)
    turn = (beta - np.arccos(radius / d) + np.pi / 2) % (2 * np.pi)
    return radius * turn + np.sqrt(d * d - radius * radius), turn


class Patient:
    def __init__(self, folder):
        self.folder = folder
        ref = nib.load(str(folder / "pleuralBoundary.nii.gz"))
        self.affine = ref.affine
        self.lung = np.asarray(ref.dataobj) > 0
        obstacle = ndimage.binary_dilation(self.lung) & ~self.lung
        for name in ("bronchialTree", "vessels", "fissures"):
            obstacle |= np.asarray(nib.load(str(folder / f"{name}.nii.gz")).dataobj) > 0
        self.obstacle_ijk = np.argwhere(obstacle)
        del obstacle
        self.obstacle_ras = nib.affines.apply_affine(self.affine, self.obstacle_ijk)
        self.tree = cKDTree(self.obstacle_ras)
        self.shape = self.lung.shape
        self.target = np.loadtxt(folder / "target.txt").reshape(3)
        spacing = np.sqrt((self.affine[:3, :3] ** 2).sum(axis=0))
        self.r_voxel = 0.5 * np.linalg.norm(spacing) + 0.5 * NEEDLE_DIAMETER_MM
        self.inverse = np.linalg.inv(self.affine)

    def in_lung(self, x):
        i, j, k = np.rint(nib.affines.apply_affine(self.inverse, x)).astype(int)
        n = self.shape
        return 0 <= i < n[0] and 0 <= j < n[1] and 0 <= k < n[2] and bool(self.lung[i, j, k])

    def random_targets(self, start, radius, count, seed):
        """count points a needle of `radius` reaches from the start by an arc and a line."""
        rng = np.random.default_rng(seed)
        out, tries = [], 0
        while len(out) < count and tries < 200000:
            tries += 1
            x = start[:3, 3] + rng.uniform(-NEEDLE_LENGTH_MM, NEEDLE_LENGTH_MM, 3)
            reach = arc_then_straight(start, x, radius)
            if reach is None or reach[0] > NEEDLE_LENGTH_MM - 1 or reach[1] > 0.9 * np.radians(ANGLE_LIMIT_DEG):
                continue
            if not self.in_lung(x) or self.tree.query(x)[0] < self.r_voxel + TARGET_MARGIN_MM:
                continue
            out.append(x)
        return out

    def write_obstacles(self, inputs, start):
        inputs.mkdir(parents=True, exist_ok=True)
        near = np.linalg.norm(self.obstacle_ras - start[:3, 3], axis=1) <= OBSTACLE_REACH_MM
        with open(inputs / "obstacles.txt", "w") as f:
            for row in self.affine:
                f.write(" ".join(f"{v:.10g}" for v in row) + "\n")
            f.write(" ".join(str(n) for n in self.shape) + "\n")
            np.savetxt(f, self.obstacle_ijk[near], fmt="%d")
        return int(near.sum())


def write_peer_problem(inputs, start, target, radius):
    (inputs / "needle_parameters.txt").write_text(
        f"{radius} {NEEDLE_DIAMETER_MM} {NEEDLE_LENGTH_MM} {ANGLE_LIMIT_DEG}\n")
    w, x, y, z = quaternion(start[:3, :3])
    p, t = start[:3, 3], target
    (inputs / "start_and_goal_poses.txt").write_text(
        f"{p[0]:.6f} {p[1]:.6f} {p[2]:.6f} {w:.9f} {x:.9f} {y:.9f} {z:.9f}\n"
        f"{t[0]:.6f} {t[1]:.6f} {t[2]:.6f} 1 0 0 0\n")


def at_budget(sols, budget):
    within = [c for s, c in sols if s <= budget]
    return min(within) if within else None


def peer_run(exe, peer, seed, tag, budget):
    """Runs the peer, stops it once it has printed its results, returns what it found."""
    log = peer / "data/output" / f"{tag}.log"
    t = time.perf_counter()
    with open(log, "w") as out:
        proc = subprocess.Popen([str(exe), "0", "0", str(seed), tag], cwd=peer / "build", stdout=out,
                                stderr=subprocess.STDOUT, start_new_session=True)
        done_at = None
        while proc.poll() is None:
            time.sleep(0.2)
            text = log.read_text(errors="replace")
            if done_at is None and ("Result path written" in text or
                                    ("no solution found" in text and "vertices written" in text)):
                done_at = time.perf_counter()
            if done_at is not None and time.perf_counter() - done_at > 1.0:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
                break
            if time.perf_counter() - t > budget + 600:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
                break
    text = log.read_text(errors="replace")
    sols = [(float(m.group(1)), float(m.group(2))) for m in map(RESULT_LINE.match, text.splitlines()) if m]
    sols = [s for s in sols if s[0] >= 0]
    out = {"wall_s": time.perf_counter() - t, "solutions": len(sols),
           "first_s": sols[0][0] if sols else None,
           "found_1s": bool(sols) and sols[0][0] <= 1.0, "found": bool(sols),
           "length_1s_mm": at_budget(sols, 1.0), "length_mm": min(c for _, c in sols) if sols else None}
    for sentence in ("Goal point not in FRS", "Exceed maximum insertion distance", "Goal point is in collision",
                     "Start point is in collision", "Reachable workspace is not connected to the goal"):
        if sentence in text:
            out["invalid"] = sentence
            m = NEED_RADIUS.search(text)
            if m:
                out["needs_radius_mm"] = float(m.group(1))
    if "exact solution" not in text and sols:
        out["approximate"] = True
    paths = sorted((peer / "data/output").glob(f"*_{tag}_org.txt"))
    out["path_file"] = str(paths[-1]) if paths else None
    return out


def orthonormal(t):
    a = np.array([1.0, 0, 0]) if abs(t[0]) < 0.9 else np.array([0, 1.0, 0])
    u = np.cross(t, a)
    u /= np.linalg.norm(u)
    return u, np.cross(t, u)


def densify(points, t0, r_min, step=0.25):
    """Poses at most `step` apart along the peer's path: from its start pose, the circular arc
    tangent to the current direction through each next waypoint. The peer prints 6 significant
    digits (0.01 mm at 1000 mm), which over its shortest edges (0.1 mm) would fake a sharp bend: an
    arc sharper than r_min is taken at r_min toward the waypoint, and how far it then misses the
    waypoint is returned (a few micrometres where it happens)."""
    pos, tan = points[0], t0 / np.linalg.norm(t0)
    ps, ts, moved = [pos], [tan], 0.0
    for p1 in points[1:]:
        c = p1 - pos
        length = np.linalg.norm(c)
        if length < 1e-9:
            continue
        along = c @ tan
        perp = c - along * tan
        h = np.linalg.norm(perp)
        if h < 1e-9 * length:
            n = int(np.ceil(length / step))
            ps += [pos + c * q / n for q in range(1, n + 1)]
            ts += [tan] * n
            pos = p1
            continue
        e = perp / h
        r = length * length / (2 * h)  # the circle through p1 tangent to the direction at pos
        sweep = 2 * np.arctan2(h, along)
        if r < r_min:
            r = r_min
            sweep = np.arctan2(along, r - h) % (2 * np.pi)
        n = max(1, int(np.ceil(r * sweep / step)))
        for q in range(1, n + 1):
            phi = sweep * q / n
            ps.append(pos + r * np.sin(phi) * tan + r * (1 - np.cos(phi)) * e)
            ts.append(np.cos(phi) * tan + np.sin(phi) * e)
        moved = max(moved, float(np.linalg.norm(ps[-1] - p1)))
        pos, tan = ps[-1], ts[-1] / np.linalg.norm(ts[-1])
    return ps, ts, moved


def peer_plan_file(path_file, target_ras, robot, out_file):
    """The peer's path (x y z qx qy qz qw per line, RAS) as a needle-only lungplan plan (LPS)."""
    rows = np.loadtxt(path_file, ndmin=2)
    lps = np.array([-1.0, -1.0, 1.0])
    points = [row[:3] * lps for row in rows]
    ps, ts, moved = densify(points, z_axis(*rows[0, 3:7]) * lps, robot["needle_min_radius_mm"])
    poses = []
    for p, t in zip(ps, ts):
        t = t / np.linalg.norm(t)
        u, v = orthonormal(t)
        poses.append([u[0], v[0], t[0], p[0], u[1], v[1], t[1], p[1], u[2], v[2], t[2], p[2], 0, 0, 0, 1])
    plan = {"format": "lungplan.plan/1", "coordinate_system": "LPS", "id": "peer", "status": "found",
            "target": list(target_ras * lps), "robot": robot,
            "constraints": {"needle_only": True, "start_clearance_waived_mm": 3.0,
                            "goal_tolerance_mm": GOAL_TOLERANCE_MM},
            "stages": {"needle": poses}, "cost": 0.0, "time_to_first_plan_s": 0.0, "details": {"planner": "unc"}}
    out_file.write_text(json.dumps(plan))
    return moved


def lungplan_run(bin_dir, cfg, start_file, target, seed, threads, budget, ws):
    cmd = [str(bin_dir / "lungplan-plan"), "--config", str(cfg), "--needle-only", "--start-pose", str(start_file),
           "--frame", "RAS", f"--target={target[0]},{target[1]},{target[2]}", "--time-limit", f"{budget:g}",
           "--threads", str(threads), "--seed", str(seed), "--goal-tolerance", f"{GOAL_TOLERANCE_MM:g}"]
    t = time.perf_counter()
    p = run(cmd, timeout=budget + 300)
    plan_file = ws / "plans/point1.json"
    plan = json.loads(plan_file.read_text()) if plan_file.exists() else {}
    history = [(h["time_s"], h["cost"]) for h in plan.get("history", [])]
    found = plan.get("status") == "found"
    out = {"exit": p.returncode, "wall_s": time.perf_counter() - t, "found": found,
           "first_s": plan.get("time_to_first_plan_s") if found else None,
           "found_1s": found and plan.get("time_to_first_plan_s", 9) <= 1.0,
           "length_1s_mm": at_budget(history, 1.0), "length_mm": plan.get("lengths_mm", {}).get("needle"),
           "miss": plan.get("details", {}).get("miss"), "status": plan.get("status")}
    if not plan:
        out["error"] = p.stderr.strip()[-300:]
    if found:
        v = run([str(bin_dir / "lungplan-verify"), "--workspace", str(ws), str(plan_file)])
        out["verified"] = v.returncode == 0
        if not out["verified"]:
            out["violation"] = (v.stdout + v.stderr).strip()[-300:]
    bound = plan.get("details", {}).get("reach_bound", {})
    out["radius_that_reaches_mm"] = bound.get("largest_radius_that_reaches_mm")
    return out, plan.get("robot")


def verify_peer(bin_dir, ws, run_, target, robot, scratch):
    if not run_["found"] or not run_.get("path_file"):
        return
    plan_file = scratch / "peer_plan.json"
    run_["conversion_moved_mm"] = peer_plan_file(run_["path_file"], target, robot, plan_file)
    v = run([str(bin_dir / "lungplan-verify"), "--workspace", str(ws), str(plan_file)])
    run_["verified"] = v.returncode == 0
    run_.pop("violation", None)
    if not run_["verified"]:
        run_["violation"] = (v.stdout + v.stderr).strip()[-300:]


def summary(runs):
    firsts = [r["first_s"] for r in runs if r["found"]]
    return {"runs": len(runs), "found_1s": sum(r["found_1s"] for r in runs), "found": sum(r["found"] for r in runs),
            "verified": sum(r.get("verified", False) for r in runs),
            "median_first_s": statistics.median(firsts) if firsts else None,
            "mean_first_s": statistics.mean(firsts) if firsts else None}


def fmt(v, digits=3):
    return "-" if v is None else f"{v:.{digits}f}"


def median_or_none(values):
    values = [v for v in values if v is not None]
    return statistics.median(values) if values else None


def report(rows, a, out):
    keys = sorted({k for row in rows for k in row["runs"]}, key=lambda k: (not k.startswith("lungplan"), k))
    md = [f"# lungplan --needle-only beside the UNC planner ({time.strftime('%Y-%m-%d %H:%M')}, {os.cpu_count()} cores)",
          "",
          f"Problems: each Med-MPD start pose to the nodule and {a.random_targets} random target(s) per start pose "
          f"within reach; needle radii {a.radii} mm, 1 mm, 120 mm; goal tolerance {GOAL_TOLERANCE_MM:g} mm for both. "
          f"Each run has {a.budget:g} s. lungplan: seeds 1-{a.seeds} with one thread (`lungplan_t1`), seed 1 with "
          f"{a.threads.split(',')[-1]} threads (`lungplan_t2`). The peer (`rrt`, `rcs`): seeds 1-{a.peer_seeds}, one "
          "thread. Times: to the first plan, from the search's start (lungplan: after loading the workspace and "
          "building the fields; the peer: after loading its obstacles). Length: the needle's, mm, of the best plan "
          "by 1 s and by the end of the budget. Verified: lungplan-verify on every plan (the peer's converted).", ""]
    for radius in sorted({row["radius_mm"] for row in rows}, reverse=True):
        sub = [row for row in rows if row["radius_mm"] == radius]
        md += [f"## Radius {radius:g} mm ({len(sub)} problems)", "",
               "| planner | runs | found in 1 s | found in the budget | verified | median first (s) | mean first (s) |",
               "| --- | --- | --- | --- | --- | --- | --- |"]
        for k in keys:
            s = summary([r for row in sub for r in row["runs"].get(k, [])])
            md.append(f"| {k} | {s['runs']} | {s['found_1s']} | {s['found']} | {s['verified']} | "
                      f"{fmt(s['median_first_s'], 4)} | {fmt(s['mean_first_s'], 4)} |")
        md.append("")
    md += ["## Against the better peer, run by run (seed 1, one thread)", "",
           "On the problems both lungplan (seed 1, one thread) and the peer (seed 1) solved: the ratio of the "
           "peer's time to first plan to lungplan's (median), and the needle lengths by 1 s and by the budget's end "
           "(median of lungplan's minus the peer's, mm; negative: lungplan's is shorter).", "",
           "| radius | peer | both solved | median time ratio (peer / lungplan) | peer median first (s) | "
           "lungplan median first (s) | length difference by 1 s (mm) | by the end (mm) |",
           "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for radius in sorted({row["radius_mm"] for row in rows}, reverse=True):
        sub = [row for row in rows if row["radius_mm"] == radius]
        for peer in ("rrt", "rcs"):
            pairs = [(row["runs"]["lungplan_t1"][0], row["runs"][peer][0]) for row in sub
                     if row["runs"]["lungplan_t1"][0]["found"] and row["runs"][peer][0]["found"]]
            ratios = [p["first_s"] / max(lp["first_s"], 1e-6) for lp, p in pairs]
            d1 = [lp["length_1s_mm"] - p["length_1s_mm"] for lp, p in pairs
                  if lp["length_1s_mm"] is not None and p["length_1s_mm"] is not None]
            d5 = [lp["length_mm"] - p["length_mm"] for lp, p in pairs]
            md.append(f"| {radius:g} | {peer} | {len(pairs)} | {fmt(median_or_none(ratios), 1)} | "
                      f"{fmt(median_or_none([p['first_s'] for _, p in pairs]), 4)} | "
                      f"{fmt(median_or_none([lp['first_s'] for lp, _ in pairs]), 5)} | {fmt(median_or_none(d1), 2)} | "
                      f"{fmt(median_or_none(d5), 2)} |")
    md += ["", "## Out of reach", "",
           "Problems lungplan called outside the needle's reachable set (its exact bound, before any search), and "
           "what the peer said of them (its FRS test, its insertion-length test or its workspace-connectivity test, "
           "before it plans).", "",
           "| patient | start | target | radius | lungplan | radius that reaches (lungplan) | RRT says | RCS says |",
           "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    agree = disagree = 0
    for row in rows:
        lp = row["runs"]["lungplan_t1"][0]
        if lp.get("miss") != "out_of_reach":
            continue
        said = [row["runs"][k][0].get("invalid") for k in ("rrt", "rcs")]
        agree += all(said)
        disagree += not all(said)
        need = [row["runs"][k][0].get("needs_radius_mm") for k in ("rrt", "rcs")]
        md.append(f"| {row['patient']} | {row['start']} | {row['target']} | {row['radius_mm']:g} | out of reach | "
                  f"{fmt(lp.get('radius_that_reaches_mm'), 1)} | {said[0] or 'planned'}"
                  f"{' (' + fmt(need[0], 1) + ')' if need[0] else ''} | {said[1] or 'planned'}"
                  f"{' (' + fmt(need[1], 1) + ')' if need[1] else ''} |")
    md += ["", f"The peer says so too: {agree} of {agree + disagree}.", "",
           "## Every problem (seed 1)", "",
           "| patient | start | target | radius | " + " | ".join(f"{k} first (s) / length (mm)" for k in keys) + " |",
           "| --- | --- | --- | --- | " + " | ".join("---" for _ in keys) + " |"]
    for row in rows:
        cells = []
        for k in keys:
            r = row["runs"][k][0]
            mark = "" if not r["found"] else (" ✓" if r.get("verified") else " ✗")
            cells.append(f"{fmt(r['first_s'], 4)} / {fmt(r['length_mm'], 1)}{mark}" if r["found"]
                         else (r.get("miss") or r.get("invalid") or "none"))
        md.append(f"| {row['patient']} | {row['start']} | {row['target']} | {row['radius_mm']:g} | " +
                  " | ".join(cells) + " |")
    failed = [(row, k, r) for row in rows for k, runs in row["runs"].items() for r in runs
              if r["found"] and not r.get("verified")]
    moved = [r["conversion_moved_mm"] for row in rows for k in ("rrt", "rcs") for r in row["runs"].get(k, [])
             if "conversion_moved_mm" in r]
    md += ["", f"Plans failing verification: {len(failed)}. Converting the peer's paths moved a waypoint by at most "
               f"{fmt(max(moved) if moved else None, 4)} mm (its printed precision)."]
    for row, k, r in failed:
        lines = (r.get("violation") or "no path file").splitlines()
        md.append(f"- {row['patient']} start {row['start']} {row['target']} r={row['radius_mm']:g} {k}: "
                  f"{(lines[1] if len(lines) > 1 else lines[0]).strip()[:200]}")
    md += ["", "Generated by `bench/peer_unc.py`; every run in `runs.json`."]
    out.mkdir(parents=True, exist_ok=True)
    (out / "runs.json").write_text(json.dumps(rows, indent=1) + "\n")
    (out / "report.md").write_text("\n".join(md) + "\n")


def needle_config(path, ws, radius):
    """A config of the workspace alone with the benchmark's needle of `radius`; path length, the
    peer's cost, as lungplan's cost too."""
    path.write_text(f"workspace: {ws}\nrobot:\n  needle_min_radius_mm: {radius}\n"
                    f"  needle_diameter_mm: {NEEDLE_DIAMETER_MM}\n  needle_max_length_mm: {NEEDLE_LENGTH_MM}\n"
                    "planner:\n  cost: length\n")
    return path


def reverify(a, bin_dir, data, tmp):
    """Converts and verifies every peer plan of OUT/runs.json again (after a change to the
    converter), on a copy of each workspace whose plan stage is first run with the problem's
    needle so that lungplan-verify holds the plans to it."""
    out = Path(a.out)
    rows = json.loads((out / "runs.json").read_text())
    for name in sorted({row["patient"] for row in rows}):
        ws = tmp / f"reverify-ws-{name}"
        if not ws.exists():
            shutil.copytree(tmp / f"ws-{name}", ws)
        for radius in sorted({row["radius_mm"] for row in rows if row["patient"] == name}):
            cfg = needle_config(tmp / f"reverify-{name}-r{radius:g}.yaml", ws, radius)
            folder = data / "med-mpd" / name
            target = np.loadtxt(folder / "target.txt").reshape(3)
            _, robot = lungplan_run(bin_dir, cfg, folder / "start1.txt", target, 1, 1, 0.01, ws)
            if robot is None:
                die(f"reverify: no plan file from {cfg}", 1)
            for row in rows:
                if row["patient"] != name or row["radius_mm"] != radius:
                    continue
                for k in ("rrt", "rcs"):
                    for r in row["runs"].get(k, []):
                        verify_peer(bin_dir, ws, r, np.array(row["target_ras"]), robot, tmp)
    report(rows, a, out)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", default=os.environ.get("LUNGPLAN_DATA", "../shared/data"))
    ap.add_argument("--peer", default=None, help="the peer's source (default DATA/../peers/unc-steerable-needle-planner)")
    ap.add_argument("--bin", default="build/bin")
    ap.add_argument("--seeds", type=int, default=2, help="lungplan's seeds with one thread (default 2)")
    ap.add_argument("--peer-seeds", type=int, default=1, help="the peer's seeds (default 1)")
    ap.add_argument("--threads", default="1,2", help="lungplan's thread counts (the second: seed 1 only)")
    ap.add_argument("--radii", default="100,50")
    ap.add_argument("--random-targets", type=int, default=1, help="random targets per start pose (default 1)")
    ap.add_argument("--budget", type=float, default=5.0, help="seconds per run (default 5)")
    ap.add_argument("--patients", default=",".join(PATIENTS), help="Med-MPD patients (default both)")
    ap.add_argument("--starts", default="1,2,3,4,5", help="start poses (default all five)")
    ap.add_argument("--out", default="bench/results/peer-unc")
    ap.add_argument("--reverify", action="store_true",
                    help="only convert and verify the peer's plans of OUT/runs.json again, and redo the report")
    a = ap.parse_args()
    data = Path(a.data).resolve()
    src = Path(a.peer).resolve() if a.peer else data.parent / "peers/unc-steerable-needle-planner"
    if not src.exists():
        die(f"no peer at {src}", 3)
    bin_dir = Path(a.bin).resolve()
    if not (bin_dir / "lungplan-plan").exists():
        die(f"--bin {a.bin}: no lungplan-plan; build first", 3)
    radii = [float(r) for r in a.radii.split(",")]
    threads = [int(t) for t in a.threads.split(",")]
    tmp = Path(os.environ.get("TMPDIR", "/tmp")) / "lungplan-peer-unc"
    tmp.mkdir(parents=True, exist_ok=True)
    if a.reverify:
        reverify(a, bin_dir, data, tmp)
        print(f"peer_unc.py: {Path(a.out) / 'report.md'}", file=sys.stderr)
        return
    peer, exe = build_peer(src, tmp, a.budget)
    (peer / "data/output").mkdir(parents=True, exist_ok=True)
    shutil.copy(src / "data/input/costs.txt", peer / "data/input/costs.txt")
    rows, tag = [], 0
    for pi, name in enumerate(a.patients.split(",")):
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
        for k in (int(v) for v in a.starts.split(",")):
            start_file = folder / f"start{k}.txt"
            start = np.loadtxt(start_file)
            n_obstacles = patient.write_obstacles(peer / "data/input", start)
            for radius in radii:
                cfg = needle_config(tmp / f"{name}-r{radius:g}.yaml", ws, radius)
                targets = [("nodule", patient.target)]
                randoms = patient.random_targets(start, radius, a.random_targets, seed=1000 * pi + 10 * k + int(radius))
                targets += [(f"random{q + 1}", x) for q, x in enumerate(randoms)]
                for label, target in targets:
                    row = {"patient": name, "start": k, "target": label, "target_ras": list(map(float, target)),
                           "radius_mm": radius, "peer_obstacle_voxels": n_obstacles, "runs": {}}
                    robot = None
                    for seed in range(1, a.seeds + 1):
                        r, robot = lungplan_run(bin_dir, cfg, start_file, target, seed, threads[0], a.budget, ws)
                        row["runs"].setdefault("lungplan_t1", []).append(r)
                    for t in threads[1:]:
                        r, _ = lungplan_run(bin_dir, cfg, start_file, target, 1, t, a.budget, ws)
                        row["runs"].setdefault(f"lungplan_t{t}", []).append(r)
                    write_peer_problem(peer / "data/input", start, target, radius)
                    for planner in ("rrt", "rcs"):
                        for seed in range(1, a.peer_seeds + 1):
                            tag += 1
                            r = peer_run(exe[planner], peer, seed, f"{planner}{tag}", a.budget)
                            if robot:
                                verify_peer(bin_dir, ws, r, target, robot, tmp)
                            row["runs"].setdefault(planner, []).append(r)
                    rows.append(row)
                    s = {k2: summary(v) for k2, v in row["runs"].items()}
                    print(f"[peer_unc] {name} start{k} {label} r={radius:g}: " +
                          ", ".join(f"{k2} {v['found']}/{v['runs']} first {fmt(v['median_first_s'], 4)} s"
                                    for k2, v in s.items()), file=sys.stderr, flush=True)
                    report(rows, a, Path(a.out))  # after every problem: an interrupted run keeps what it has
    print(f"peer_unc.py: {Path(a.out) / 'report.md'}", file=sys.stderr)


if __name__ == "__main__":
    main()
