#!/usr/bin/python3
"""The segmentation scored on CTs rendered from Med-MPD's expert masks (lungplan-phantom
--from-masks), per patient and noise level.

    /usr/bin/python3 bench/from_masks.py --data ../shared/data --bin build/bin --work /tmp/fm \\
        [--patients 1,5] [--noise 25,60] [--out bench/results/from-masks]
        [--render noise_grain_mm=1,texture_hu=30 --name hard]

For each patient and noise: renders the CT (seed 1), runs segmentation and skeleton on it
(`lungplan run --until skeleton`), scores the workspace with lungplan-eval against the rendered
truth, and writes OUT/PATIENT-NOISE.json (the scores) plus OUT/summary.md (one row each: lobe
Dice mean and per lobe, airway TD, BD and precision, lung Dice, the planning regions found, and
the segmentation and skeleton stages' wall time and peak memory from their manifests).
--render gives the renderer's other input.phantom keys (the --from-masks ones: noise_grain_mm,
texture_hu, texture_mm, emphysema, slice_thickness_mm; docs/config-reference.md) for every CT, and
--name tags those runs' files. --report-only rebuilds the summary from an earlier run's workspaces.
Exits 1 when a step fails.
"""
import argparse
import json
import subprocess
import sys
from pathlib import Path


def run(cmd, log):
    with open(log, "w") as f:
        r = subprocess.run(cmd, stdout=f, stderr=subprocess.STDOUT)
    if r.returncode != 0:
        sys.exit(f"from_masks.py: {' '.join(cmd)} failed ({r.returncode}); see {log}")


def stage_figures(ws, stage):
    m = json.loads((ws / stage / "manifest.json").read_text())
    return m["wall_time_s"], m["peak_memory_bytes"] / 1e9


def render_config(args, tag):
    """A config of the renderer's keys from --render (input.phantom.KEY: VALUE)."""
    cfg = args.work / f"render-{tag}.yaml"
    keys = dict(kv.split("=", 1) for kv in args.render.split(",") if kv)
    text = f"workspace: {args.work / 'unused'}\n"  # a config names one; --from-masks writes none
    if keys:
        text += "input:\n  phantom:\n" + "".join(f"    {k}: {v}\n" for k, v in keys.items())
    cfg.write_text(text)
    return cfg


def one(args, patient, noise, out):
    tag = f"p{patient}-{noise}" + (f"-{args.name}" if args.name else "")
    work, phantom, ws = args.work, args.work / tag, args.work / f"ws-{tag}"
    score_file = out / f"{tag}.json"
    if not args.report_only:
        run([str(args.bin / "lungplan-phantom"), "--from-masks", str(args.data / "med-mpd" / f"Patient{patient}"),
             "--out", str(phantom), "--phantom-noise-hu", str(noise), "--config", str(render_config(args, tag))],
            work / f"render-{tag}.log")
        cfg = work / f"{tag}.yaml"
        cfg.write_text(f"workspace: {ws}\ninput:\n  ct: {phantom / 'ct.nii.gz'}\n")
        run([str(args.bin / "lungplan"), "run", str(cfg), "--until", "skeleton", "--force", "segmentation"],
            work / f"run-{tag}.log")
        run([str(args.bin / "lungplan-eval"), "--truth", str(phantom), "--workspace", str(ws), "--json", str(score_file)],
            work / f"eval-{tag}.log")
    score = json.loads(score_file.read_text())
    labels = json.loads((ws / "segmentation" / "labels.json").read_text())
    seg_s, seg_gb = stage_figures(ws, "segmentation")
    sk_s, sk_gb = stage_figures(ws, "skeleton")
    score["run"] = {"segmentation_s": seg_s, "segmentation_peak_gb": seg_gb, "skeleton_s": sk_s,
                    "skeleton_peak_gb": sk_gb, "regions": list(labels["lungs"].values())}
    score_file.write_text(json.dumps(score, indent=1) + "\n")
    return tag, score


def td_from(airways, radius):
    """TD over the truth's branches of at least `radius` mm, as lungplan-eval scores it."""
    for b in airways.get("by_radius", {}).get("from", []):
        if abs(b["min_mm"] - radius) < 1e-9:
            return f"{b['tree_length_detected']:.3f}"
    return "-"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--bin", type=Path, required=True)
    ap.add_argument("--work", type=Path, required=True)
    ap.add_argument("--patients", default="1,5")
    ap.add_argument("--noise", default="25,60")
    ap.add_argument("--out", type=Path, default=Path("bench/results/from-masks"))
    ap.add_argument("--render", default="", help="KEY=VALUE,... of input.phantom for the renderer")
    ap.add_argument("--name", default="", help="a tag for these runs' files (with --render)")
    ap.add_argument("--report-only", action="store_true")
    args = ap.parse_args()
    args.work.mkdir(parents=True, exist_ok=True)
    args.out.mkdir(parents=True, exist_ok=True)
    rows = ["| CT | regions found | lobe Dice mean | per lobe | airway TD | TD, radius >= 0.75 mm | BD | precision | "
            "lung Dice | segmentation (s, GB) | skeleton (s, GB) |", "|" + " --- |" * 11]
    for p in args.patients.split(","):
        for n in args.noise.split(","):
            tag, s = one(args, int(p), int(n), args.out)
            lobes = s.get("lobes", {})
            per = ", ".join(f"{k} {v:.3f}" for k, v in lobes.get("dice", {}).items())
            a, r = s["airways"], s["run"]
            mean = f"{lobes['dice_mean']:.3f}" if lobes else "(no lobes found)"
            label = f"P{p}, {n} HU" + (f", {args.render}" if args.render else "")
            rows.append(f"| {label} | {', '.join(s['run']['regions'])} | {mean} | {per} | "
                        f"{a['tree_length_detected']:.3f} | {td_from(a, 0.75)} | {a['branches_detected']:.3f} | "
                        f"{a['precision']:.3f} | "
                        f"{s['dice']['lungs']:.3f} | {r['segmentation_s']:.0f}, {r['segmentation_peak_gb']:.2f} | "
                        f"{r['skeleton_s']:.0f}, {r['skeleton_peak_gb']:.2f} |")
            print(rows[-1], flush=True)
    (args.out / (f"summary-{args.name}.md" if args.name else "summary.md")).write_text("\n".join(rows) + "\n")


if __name__ == "__main__":
    main()
