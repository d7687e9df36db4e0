#!/usr/bin/python3
"""The segmentation scored on CTs rendered from Med-MPD's expert masks (lungplan-phantom
--from-masks), per patient and noise level.

    /usr/bin/python3 bench/from_masks.py --data ../shared/data --bin build/bin --work /tmp/fm \\
        [--patients 1,5] [--noise 25,60] [--out bench/results/from-masks]

For each patient and noise: renders the CT (seed 1), runs segmentation and skeleton on it
(`lungplan run --until skeleton`, timed), scores the workspace with lungplan-eval against the
rendered truth, and writes OUT/PATIENT-NOISE.json (the scores) plus OUT/summary.md (one row
each: lobe Dice mean and per lobe, airway TD, BD and precision, lung Dice, the planning regions
found, seconds and peak memory of the run). Exits 1 when a step fails.
"""
import argparse
import json
import re
import subprocess
import sys
from pathlib import Path


def run(cmd, log):
    with open(log, "w") as f:
        r = subprocess.run(["/usr/bin/time", "-v"] + cmd, stdout=f, stderr=subprocess.STDOUT)
    text = Path(log).read_text()
    if r.returncode != 0:
        sys.exit(f"from_masks.py: {' '.join(cmd)} failed ({r.returncode}); see {log}")
    secs = re.search(r"Elapsed \(wall clock\) time \(h:mm:ss or m:ss\): (\S+)", text).group(1).split(":")
    peak = int(re.search(r"Maximum resident set size \(kbytes\): (\d+)", text).group(1))
    return sum(float(x) * 60**i for i, x in enumerate(reversed(secs))), peak / 1e6


def one(args, patient, noise, out):
    tag = f"p{patient}-{noise}"
    work = args.work
    phantom = work / tag
    render_s, render_gb = run([str(args.bin / "lungplan-phantom"), "--from-masks",
                               str(args.data / "med-mpd" / f"Patient{patient}"), "--out", str(phantom),
                               "--phantom-noise-hu", str(noise)], work / f"render-{tag}.log")
    cfg = work / f"{tag}.yaml"
    cfg.write_text(f"workspace: {work / ('ws-' + tag)}\ninput:\n  ct: {phantom / 'ct.nii.gz'}\n")
    seg_s, seg_gb = run([str(args.bin / "lungplan"), "run", str(cfg), "--until", "skeleton", "--force", "segmentation"],
                        work / f"run-{tag}.log")
    score_file = out / f"{tag}.json"
    run([str(args.bin / "lungplan-eval"), "--truth", str(phantom), "--workspace", str(work / ("ws-" + tag)),
         "--json", str(score_file)], work / f"eval-{tag}.log")
    score = json.loads(score_file.read_text())
    labels = json.loads((work / ("ws-" + tag) / "segmentation" / "labels.json").read_text())
    score["run"] = {"render_s": render_s, "render_peak_gb": render_gb, "segmentation_to_skeleton_s": seg_s,
                    "peak_gb": seg_gb, "regions": list(labels["lungs"].values())}
    score_file.write_text(json.dumps(score, indent=1) + "\n")
    return tag, score


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--bin", type=Path, required=True)
    ap.add_argument("--work", type=Path, required=True)
    ap.add_argument("--patients", default="1,5")
    ap.add_argument("--noise", default="25,60")
    ap.add_argument("--out", type=Path, default=Path("bench/results/from-masks"))
    args = ap.parse_args()
    args.work.mkdir(parents=True, exist_ok=True)
    args.out.mkdir(parents=True, exist_ok=True)
    rows = ["| CT | regions found | lobe Dice mean | per lobe | airway TD | BD | precision | lung Dice | "
            "segmentation + skeleton (s) | peak (GB) |", "|" + " --- |" * 10]
    for p in args.patients.split(","):
        for n in args.noise.split(","):
            tag, s = one(args, int(p), int(n), args.out)
            lobes = s.get("lobes", {})
            per = ", ".join(f"{k} {v:.3f}" for k, v in lobes.get("dice", {}).items())
            a = s["airways"]
            mean = f"{lobes['dice_mean']:.3f}" if lobes else "(no lobes found)"
            rows.append(f"| P{p}, {n} HU | {', '.join(s['run']['regions'])} | {mean} | {per} | "
                        f"{a['tree_length_detected']:.3f} | {a['branches_detected']:.3f} | {a['precision']:.3f} | "
                        f"{s['dice']['lungs']:.3f} | {s['run']['segmentation_to_skeleton_s']:.0f} | "
                        f"{s['run']['peak_gb']:.2f} |")
            print(rows[-1], flush=True)
    (args.out / "summary.md").write_text("\n".join(rows) + "\n")


if __name__ == "__main__":
    main()
