#!/usr/bin/python3
"""Plans made from a CT alone, checked against the expert masks the CT was rendered from.

    /usr/bin/python3 bench/plan_on_ct.py --data ../shared/data --bin build/bin --work /tmp/poc \\
        [--patients 5,1] [--targets 60] [--time-limit 2] [--renders NAME:KEY=V,...;...] [--baseline NAME,...]
        [--out bench/results/plan-on-ct] [--report-only] [--planner KEY=V,... --tag NAME]

Per Med-MPD patient:
1. The expert masks as a workspace (input.masks), random targets in it (`lungplan-bench targets`,
   seeded, 1 mm beyond the collision distance), planned there: the success a perfect segmentation
   gives.
2. For each render of the family (`lungplan-phantom --from-masks`, seed 1; the renderer's keys as
   --render of bench/from_masks.py), lungplan from the CT alone to plans for the same targets.
   Renders named in --baseline are planned a second time with segmentation.unmasked_tissue off
   (the masks alone, as before the CT's word: no unmasked-tissue obstacles, no CT check).
3. Every plan checked by `lungplan-verify`: on its own masks (and its CT), and with --truth against
   the expert masks (no CT check: the anatomy alone), measuring how deep each needle runs inside a
   true vessel, airway, fissure or outside the lung.
With --planner (planner keys, for example clearance_margin_mm=0.5) the renders are planned again
with those keys, in workspaces named with --tag (copied from the render's own, so that only the
plan stage runs), and written as OUT/PATIENT-RENDER-TAG.json.
Writes OUT/PATIENT-RENDER[-off].json (per plan: found on the CT, found on the masks, the truth's
violations by kind, depths) and OUT/summary.md. Exits 1 when a step fails.
"""
import argparse
import csv
import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

FAMILY = ("r25:noise_hu=25;"
          "r60g05:noise_hu=60,noise_grain_mm=0.5;"
          "r45soft:noise_hu=45,noise_grain_mm=1,blur_mm=0.9;"
          "r80g05:noise_hu=80,noise_grain_mm=0.5;"
          "r25thick:noise_hu=25,slice_thickness_mm=2.5;"
          "r25emph:noise_hu=25,emphysema=0.3;"
          "r60hard:noise_hu=60,noise_grain_mm=1.5,texture_hu=30")


def run(cmd, log, ok=(0,)):
    with open(log, "w") as f:
        r = subprocess.run([str(c) for c in cmd], stdout=f, stderr=subprocess.STDOUT)
    if r.returncode not in ok:
        sys.exit(f"plan_on_ct.py: {' '.join(map(str, cmd))} failed ({r.returncode}); see {log}")
    return r.returncode


def renders(text):
    out = {}
    for part in text.split(";"):
        if part.strip():
            name, _, keys = part.partition(":")
            out[name.strip()] = dict(kv.split("=", 1) for kv in keys.split(",") if kv)
    return out


def planner_yaml(args, extra="", keys=""):
    more = "".join(f"  {k}: {v}\n" for k, v in (kv.split("=", 1) for kv in keys.split(",") if kv))
    return (f"threads: {args.threads}\nplanner:\n  time_limit: {args.time_limit}\n  seed: 1\n" + more + extra)


def expert(args, p):
    """The expert masks' workspace, its random targets, and its plans."""
    data = args.data / "med-mpd" / f"Patient{p}"
    ws = args.work / f"p{p}-expert"
    cfg = args.work / f"p{p}-expert.yaml"
    targets = args.work / f"p{p}-targets.csv"
    masks = "".join(f"    {k}: {data / v}.nii.gz\n" for k, v in (("airways", "bronchialTree"), ("lung", "pleuralBoundary"),
                                                                  ("vessels", "vessels"), ("fissures", "fissures")))
    base = f"workspace: {ws}\ninput:\n  masks:\n{masks}"
    cfg.write_text(base)
    if not args.report_only:
        run([args.bin / "lungplan", "run", cfg, "--until", "reach"], args.work / f"p{p}-expert-reach.log")
        if not targets.exists():
            run([args.bin / "lungplan-bench", "targets", ws, "--count", args.targets, "--seed", 7, "--margin", 1,
                 "--out", targets], args.work / f"p{p}-targets.log")
    cfg.write_text(base + f"targets:\n  file: {targets}\n  frame: LPS\n" + planner_yaml(args))
    if not args.report_only:
        run([args.bin / "lungplan", "run", cfg, "--until", "plan"], args.work / f"p{p}-expert-plan.log", ok=(0, 4))
    return ws, targets


def verify(args, ws, tag, truth=None):
    out = args.work / f"{tag}-{'truth' if truth else 'own'}.json"
    cmd = [args.bin / "lungplan-verify", "--workspace", ws, "-q", "--json", out]
    if truth:
        cmd += ["--truth", truth, "--no-ct-check"]
    if not args.report_only:
        run(cmd, args.work / f"{tag}-verify-{'truth' if truth else 'own'}.log", ok=(0, 3))
    return {Path(v["file"]).stem: v for v in json.loads(out.read_text())["plans"]}


def kinds(violations, measures):
    """What a plan touches in the truth: needle in/near a vessel, airway, fissure, out of the lung or
    its lobe; the tube near a vessel; the bronchoscope (the trachea's start apart)."""
    k = set()
    short = {"a large vessel": "vessel", "an airway": "airway", "a fissure": "fissure", "the lung's edge": "outside_lung",
             "another region (lobe or lung)": "other_region", "soft tissue the CT shows": "tissue"}
    for v in violations:
        if v.startswith("the needle passes"):
            what = v.split("from an obstacle (", 1)[1].split(") at", 1)[0] if "from an obstacle (" in v else ""
            k.add("needle_near_" + short.get(what, "obstacle"))
        elif "tube passes" in v and "large vessel" in v:
            k.add("tube_vessel")
        elif v.startswith("the tube"):
            k.add("tube_other")
        elif v.startswith("bronchoscope pose") or v.startswith("the bronchoscope"):
            k.add("bronchoscope")
        elif v.startswith("the margin claims"):
            k.add("margin")
        else:
            k.add("other")
    inside = measures.get("needle_in", {})
    for what in ("vessel", "airway", "fissure", "outside_lung", "other_region"):
        if inside.get(f"{what}_mm", 0) > 0:
            k.add(f"needle_in_{what}")
    return sorted(k)


def one(args, p, name, keys, truth_dir, targets, expert_found, off=False):
    variant = "-" + args.tag if args.planner and not off else ""
    tag = f"p{p}-{name}" + ("-off" if off else "") + variant
    phantom, ws, cfg = args.work / f"p{p}-{name}-ct", args.work / f"ws-{tag}", args.work / f"{tag}.yaml"
    base_ws = args.work / f"ws-p{p}-{name}"
    if variant and not args.report_only and not ws.exists() and base_ws.is_dir():
        shutil.copytree(base_ws, ws, ignore=shutil.ignore_patterns(".lock", "plans"))
    noise = keys.get("noise_hu", "25")
    if not args.report_only and not (phantom / "ct.nii.gz").exists():
        rcfg = args.work / f"render-p{p}-{name}.yaml"
        others = {k: v for k, v in keys.items() if k != "noise_hu"}
        rcfg.write_text(f"workspace: {args.work / 'unused'}\n" +
                        ("input:\n  phantom:\n" + "".join(f"    {k}: {v}\n" for k, v in others.items()) if others else ""))
        run([args.bin / "lungplan-phantom", "--from-masks", truth_dir, "--out", phantom, "--phantom-noise-hu", noise,
             "--config", rcfg], args.work / f"render-{tag}.log")
    extra = "segmentation:\n  unmasked_tissue: false\n" if off else ""
    cfg.write_text(f"workspace: {ws}\ninput:\n  ct: {phantom / 'ct.nii.gz'}\n"
                   f"targets:\n  file: {targets}\n  frame: LPS\n" +
                   planner_yaml(args, keys=args.planner if variant else "") + extra)
    t0 = time.time()
    code = 0
    if not args.report_only:
        code = run([args.bin / "lungplan", "run", cfg, "--until", "plan"], args.work / f"{tag}-run.log", ok=(0, 3, 4))
    wall = time.time() - t0
    rows = []
    if (ws / "plans").is_dir():
        own = verify(args, ws, tag)
        truth = verify(args, ws, tag, truth_dir)
        for tid, v in truth.items():
            if tid == "summary":
                continue
            plan = json.loads((ws / "plans" / f"{tid}.json").read_text())
            found = plan["status"] == "found"
            rows.append({"target": tid, "found": found, "found_on_masks": expert_found.get(tid, False),
                         "own_valid": found and not own.get(tid, {}).get("violations"),
                         "truth": kinds(v["violations"], v["measures"]) if found else [],
                         "truth_violations": v["violations"][:4] if found else [],
                         "needle_in": v["measures"].get("needle_in", {}),
                         "tube_in_vessel_mm": v["measures"].get("tube_in_vessel_mm", 0),
                         "ct": plan.get("details", {}).get("verification", {}).get("ct", {}).get("needle_max_hu")})
    seg = json.loads((ws / "segmentation" / "manifest.json").read_text()) if (ws / "segmentation/manifest.json").exists() else {}
    result = {"patient": p, "render": name, "keys": keys, "unmasked_tissue": not off, "exit": code, "wall_s": wall,
              "planner": args.planner if variant else "", "tag": args.tag if variant else "",
              "segmentation": {k: seg.get("report", {}).get(k) for k in ("unmasked_tissue", "vessels", "airway_ml")},
              "plans": rows}
    if rows or not args.report_only:
        (args.out / f"{tag}.json").write_text(json.dumps(result, indent=1) + "\n")
    return result


UNSAFE = {"needle_near_vessel", "needle_near_airway", "needle_near_fissure", "needle_near_outside_lung",
          "needle_in_vessel", "needle_in_airway", "needle_in_fissure", "needle_in_outside_lung", "tube_vessel"}
REGION = {"needle_near_other_region", "needle_in_other_region", "tube_other"}


def summary_row(r):
    """The issue's rules: no needle touches a true vessel, airway or fissure or leaves the lung, no tube
    touches a true vessel outside the lumen (the contact rule); the lobe rule apart."""
    plans = r["plans"]
    found = [x for x in plans if x["found"]]
    expert = sum(1 for x in plans if x["found_on_masks"])
    unsafe = [x for x in found if UNSAFE & set(x["truth"])]

    def count(*kinds):
        return sum(1 for x in found if set(kinds) & set(x["truth"]))
    deepest = max([x["needle_in"].get("vessel_mm", 0) for x in found] or [0])
    label = f"P{r['patient']} {r['render']}" + ("" if r["unmasked_tissue"] else " (masks alone)")
    if r.get("planner"):
        label += f" ({r['planner'].replace(',', ', ')})"
    return (f"| {label} | {len(found)} / {len(plans)} | {expert} | {len(unsafe)} | "
            f"{count('needle_near_vessel', 'needle_in_vessel')} | {count('needle_in_vessel')} | {deepest:.1f} | "
            f"{count('needle_near_airway', 'needle_in_airway')} | {count('needle_near_fissure', 'needle_in_fissure')} | "
            f"{count('needle_near_outside_lung', 'needle_in_outside_lung')} | {count('tube_vessel')} | "
            f"{sum(1 for x in found if REGION & set(x['truth']))} | {count('bronchoscope')} |")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--bin", type=Path, required=True)
    ap.add_argument("--work", type=Path, required=True)
    ap.add_argument("--patients", default="5,1")
    ap.add_argument("--targets", type=int, default=60)
    ap.add_argument("--time-limit", type=float, default=2)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--renders", default=FAMILY)
    ap.add_argument("--only", default="", help="render names to run (default: all)")
    ap.add_argument("--baseline", default="r25,r60g05", help="renders also planned with unmasked_tissue off")
    ap.add_argument("--out", type=Path, default=Path("bench/results/plan-on-ct"))
    ap.add_argument("--report-only", action="store_true")
    ap.add_argument("--planner", default="", help="planner keys for a variant: KEY=V,...")
    ap.add_argument("--tag", default="", help="the variant's name (with --planner)")
    args = ap.parse_args()
    if bool(args.planner) != bool(args.tag):
        sys.exit("plan_on_ct.py: --planner and --tag go together")
    args.work, args.data, args.bin = args.work.resolve(), args.data.resolve(), args.bin.resolve()
    args.work.mkdir(parents=True, exist_ok=True)
    args.out.mkdir(parents=True, exist_ok=True)
    family = renders(args.renders)
    only = [n for n in args.only.split(",") if n]
    baseline = [n for n in args.baseline.split(",") if n]
    rows = ["| CT | found | found on the expert masks | unsafe on the truth | needle touches a true vessel | "
            "runs inside one | deepest (mm) | touches a true airway | touches a true fissure | leaves the lung | "
            "tube touches a true vessel | lobe rule only (needle or tube in another expert lobe) | bronchoscope room |",
            "|" + " --- |" * 13]
    for p in [int(x) for x in args.patients.split(",")]:
        truth_dir = args.data / "med-mpd" / f"Patient{p}"
        ws, targets = expert(args, p)
        expert_found = {}
        for f in (ws / "plans").glob("*.json"):
            if f.name != "manifest.json":
                expert_found[f.stem] = json.loads(f.read_text())["status"] == "found"
        print(f"P{p}: {sum(expert_found.values())} of {len(expert_found)} targets found on the expert masks", flush=True)
        for name, keys in family.items():
            if only and name not in only:
                continue
            for off in ([False, True] if name in baseline else [False]):
                r = one(args, p, name, keys, truth_dir, targets, expert_found, off)
                if not r["plans"]:  # not run (--report-only), or it stopped before planning
                    if not args.report_only:
                        label = f"P{p} {name}" + (" (masks alone)" if off else "")
                        rows.append(f"| {label} | stopped before planning (exit {r['exit']}) |" + " |" * 11)
                        print(rows[-1], flush=True)
                    continue
                rows.append(summary_row(r))
                print(rows[-1], flush=True)
    text = ("# Plans from a CT alone, checked against the expert masks (bench/plan_on_ct.py)\n\n"
            f"{args.targets} random targets per patient, planner.time_limit {args.time_limit} s, {args.threads} "
            "threads. Unsafe: a needle that touches a true vessel, airway or fissure or leaves the lung, or a tube "
            "that touches a true vessel outside the lumen, by the checker's contact rule (half a voxel's diagonal "
            "and the radius) on the expert masks. The lobe rule against the expert lobes is listed apart (the "
            "importer's lobes run on across the gaps of incomplete fissures, where no pleura parts them), and so "
            "are the bronchoscope's room (the render may cut the trachea) and the margins' witnesses.\n\n" +
            "\n".join(rows) + "\n")
    (args.out / "summary.md").write_text(text)


if __name__ == "__main__":
    main()
