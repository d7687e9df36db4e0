#!/usr/bin/python3
"""lungplan's segmentation side by side with the UNC lab's (../shared/peers/unc-lung-segmentation),
on CTs rendered from Med-MPD's expert masks (bench/from_masks.py makes them).

    /usr/bin/python3 bench/peer_segmentation.py --peer ../shared/peers/unc-lung-segmentation \\
        --bin build/bin --work /tmp/peerseg-bench --case p5-60-hard=/tmp/fm/p5-60-hard [--case ...] \\
        [--workspace p5-60-hard=/tmp/fm/ws-p5-60-hard] [--out bench/results/peer-segmentation]

For each case (a phantom folder with ct.nii.gz and truth/):
- lungplan: `lungplan run --until skeleton` on the whole CT, unless --workspace names a workspace
  already run on it; wall time and peak memory from the segmentation stage's manifest.
- the peer: run-peer.sh on the CT cropped to the truth's lungs and airways plus 10 mm (the peer
  holds two 6-double Hessian images at once: 12.9 GB on a whole 134 M-voxel Med-MPD grid, more
  than this 24 GB machine has beside the rest; the crop leaves every airway and lung voxel in),
  seeded in the trachea (the truth tree's root branch, a third of the way down: the peer asks a
  user for that seed); its BronchialTree, MajorVessels and RegionMask are put back on the whole
  grid as airways, vessels and lungs. Wall time and peak RSS from /usr/bin/time -v.
- both scored by lungplan-eval against the truth (ATM'22 TD, BD, precision; TD by truth branch
  radius; Dice of the large vessels), and the truth branches each finds that the other misses,
  by radius.
Writes OUT/CASE.json and OUT/summary.md. Exits 1 when a step fails.
"""
import argparse
import json
import re
import subprocess
import sys
from pathlib import Path

import nibabel as nib
import numpy as np

from from_masks import td_from  # bench/ is the script's folder, first on sys.path

MARGIN_MM = 10.0
LUNG_LABELS = (11, 12, 13, 14, 15, 16, 20, 21)  # parenchyma by lobe, fissure, airway lumen and wall


def run(cmd, log, **kw):
    with open(log, "w") as f:
        r = subprocess.run([str(c) for c in cmd], stdout=f, stderr=subprocess.STDOUT, **kw)
    if r.returncode != 0:
        sys.exit(f"peer_segmentation.py: {' '.join(map(str, cmd))} failed ({r.returncode}); see {log}")


def crop_box(truth):
    labels = nib.load(truth / "labels.nii.gz")
    a = np.asarray(labels.dataobj)
    where = np.nonzero(np.isin(a, LUNG_LABELS))
    zooms = labels.header.get_zooms()[:3]
    lo = [max(0, int(w.min() - MARGIN_MM / z)) for w, z in zip(where, zooms)]
    hi = [min(n, int(w.max() + 1 + MARGIN_MM / z)) for w, n, z in zip(where, a.shape, zooms)]
    return lo, hi


def crop_ct(ct_path, lo, hi, out):
    ct = nib.load(ct_path)
    a = np.asarray(ct.dataobj)[lo[0]:hi[0], lo[1]:hi[1], lo[2]:hi[2]]
    affine = ct.affine.copy()
    affine[:3, 3] = ct.affine[:3, :3] @ np.array(lo, float) + ct.affine[:3, 3]
    img = nib.Nifti1Image(np.ascontiguousarray(a).astype(np.int16), affine)
    img.set_qform(affine, code=1)
    img.set_sform(affine, code=1)
    nib.save(img, out)
    return ct


def trachea_seed(truth, ct, lo):
    """The voxel index (in the crop) a third of the way down the truth tree's root branch."""
    tree = json.loads((truth / "airway_tree.json").read_text())
    root = next(e for e in tree["edges"] if e["parent"] < 0)
    p = np.array(root["centreline"][len(root["centreline"]) // 3], float)
    if tree.get("coordinate_system", "LPS") == "LPS":
        p[:2] = -p[:2]  # to RAS, the frame of the NIfTI affine
    ijk = np.linalg.solve(ct.affine, np.append(p, 1.0))[:3]
    return [int(round(v)) - l for v, l in zip(ijk, lo)]


def peak_and_wall(time_txt):
    text = time_txt.read_text()
    rss = int(re.search(r"Maximum resident set size \(kbytes\): (\d+)", text).group(1))
    wall = re.search(r"Elapsed \(wall clock\) time \(h:mm:ss or m:ss\): ([\d:.]+)", text).group(1)
    secs = 0.0
    for part in wall.split(":"):
        secs = secs * 60 + float(part)
    return secs, rss / 1e6


def paste_back(peer_out, ct, lo, hi, seg_dir):
    seg_dir.mkdir(parents=True, exist_ok=True)
    for src, dst in (("BronchialTree", "airways"), ("MajorVessels", "vessels"), ("RegionMask", "lungs")):
        part = np.asarray(nib.load(peer_out / f"{src}.nii").dataobj) > 0
        whole = np.zeros(ct.shape, np.uint8)
        whole[lo[0]:hi[0], lo[1]:hi[1], lo[2]:hi[2]] = part
        img = nib.Nifti1Image(whole, ct.affine, ct.header)
        img.set_data_dtype(np.uint8)
        img.header["scl_slope"], img.header["scl_inter"] = 1, 0
        nib.save(img, seg_dir / f"{dst}.nii.gz")


def run_peer(args, name, phantom, work):
    truth = phantom / "truth"
    lo, hi = crop_box(truth)
    work.mkdir(parents=True, exist_ok=True)
    ct = crop_ct(phantom / "ct.nii.gz", lo, hi, work / "input.nii")
    seed = trachea_seed(truth, ct, lo)
    out = work / "out"
    if not (out / "time.txt").exists() or args.rerun:
        run([args.peer / "run-peer.sh", "--ijk", work / "input.nii", out, *seed], work / "run-peer.log")
    paste_back(out, ct, lo, hi, work / "segmentation")
    wall, peak = peak_and_wall(out / "time.txt")
    return {"crop_lo": lo, "crop_hi": hi, "seed_ijk": seed, "wall_s": wall, "peak_gb": peak,
            "segmentation": str(work / "segmentation")}


def run_lungplan(args, name, phantom, work):
    ws = args.workspaces.get(name)
    if ws is None:
        work.mkdir(parents=True, exist_ok=True)
        ws = work / "ws"
        cfg = work / "lungplan.yaml"
        cfg.write_text(f"workspace: {ws}\ninput:\n  ct: {phantom / 'ct.nii.gz'}\n")
        run([args.bin / "lungplan", "run", cfg, "--until", "skeleton", "--force", "segmentation"], work / "run.log")
    m = json.loads((Path(ws) / "segmentation" / "manifest.json").read_text())
    return {"workspace": str(ws), "wall_s": m["wall_time_s"], "peak_gb": m["peak_memory_bytes"] / 1e9,
            "segmentation": str(Path(ws) / "segmentation")}


def score(args, phantom, seg_dir, out_json, log):
    run([args.bin / "lungplan-eval", "--truth", phantom, "--segmentation", seg_dir, "--json", out_json], log)
    return json.loads(Path(out_json).read_text())


def misses_by_radius(found, other):
    """Truth branches `found` detects and `other` does not, counted per radius bin."""
    bins = {}
    f, o = (set(x["airways"]["by_radius"]["detected_branch_ids"]) for x in (found, other))
    for b in found["airways"]["by_radius"]["bins"]:
        ids = set(b["branch_ids"])
        top = "" if b["max_mm"] > 100 else f"{b['max_mm']:g}"
        bins[f"{b['min_mm']:g}-{top} mm"] = len((f - o) & ids)
    return bins


def one(args, name, phantom):
    work = args.work / name
    work.mkdir(parents=True, exist_ok=True)  # with --workspace, lungplan's run makes no folder here
    res = {"case": name, "ct": str(phantom / "ct.nii.gz")}
    for who, fn in (("lungplan", run_lungplan), ("peer", run_peer)):
        res[who] = fn(args, name, phantom, work / who)
        res[who]["score"] = score(args, phantom, res[who]["segmentation"], work / f"{who}-eval.json",
                                  work / f"{who}-eval.log")
    res["peer_finds_lungplan_misses"] = misses_by_radius(res["peer"]["score"], res["lungplan"]["score"])
    res["lungplan_finds_peer_misses"] = misses_by_radius(res["lungplan"]["score"], res["peer"]["score"])
    (args.out / f"{name}.json").write_text(json.dumps(res, indent=1) + "\n")
    return res


def row(res, who):
    r = res[who]
    a, d = r["score"]["airways"], r["score"]["dice"]
    return (f"| {res['case']} | {who} | {a['tree_length_detected']:.3f} | {td_from(a, 0.75)} | "
            f"{a['branches_detected']:.3f} | "
            f"{a['precision']:.3f} | {d['large_vessels']:.3f} | {r['wall_s']:.0f} | {r['peak_gb']:.2f} |")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--peer", type=Path, required=True)
    ap.add_argument("--bin", type=Path, required=True)
    ap.add_argument("--work", type=Path, required=True)
    ap.add_argument("--case", action="append", required=True, help="NAME=PHANTOM_FOLDER")
    ap.add_argument("--workspace", action="append", default=[], help="NAME=WORKSPACE already run on it")
    ap.add_argument("--out", type=Path, default=Path("bench/results/peer-segmentation"))
    ap.add_argument("--rerun", action="store_true", help="run the peer again though its output is there")
    args = ap.parse_args()
    args.peer, args.work = args.peer.resolve(), args.work.resolve()
    args.workspaces = dict(w.split("=", 1) for w in args.workspace)
    args.out.mkdir(parents=True, exist_ok=True)
    rows = ["| case | segmentation | airway TD | TD, radius >= 0.75 mm | BD | precision | large-vessel Dice | "
            "wall s | peak GB |", "|" + " --- |" * 9]
    misses = ["| case | peer finds, lungplan misses (branches by radius) | lungplan finds, peer misses |",
              "| --- | --- | --- |"]
    for c in args.case:
        name, folder = c.split("=", 1)
        res = one(args, name, Path(folder).resolve())
        rows += [row(res, "lungplan"), row(res, "peer")]
        misses.append(f"| {name} | {res['peer_finds_lungplan_misses']} | {res['lungplan_finds_peer_misses']} |")
        print("\n".join(rows[-2:]), flush=True)
    (args.out / "summary.md").write_text("\n".join(rows) + "\n\n" + "\n".join(misses) + "\n")


if __name__ == "__main__":
    main()
