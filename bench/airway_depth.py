#!/usr/bin/python3
"""Which truth airways a segmentation misses, by radius, and how dark their lumen is in the CT.

    /usr/bin/python3 bench/airway_depth.py NAME=PHANTOM_DIR:WORKSPACE [...] [--out FILE.md]

PHANTOM_DIR is a CT rendered by lungplan-phantom (--from-masks or the phantom itself: ct.nii.gz,
truth/airway_tree.json, truth/labels.nii.gz); WORKSPACE is a lungplan workspace segmented from that
CT (segmentation/airways.nii.gz). For each radius band of the truth tree's centreline points: the
truth length, the share of it inside the segmented lumen, and the median CT value at those
centreline points (the lumen's core), for the points found and for those missed, beside the median
of the parenchyma. Points are weighed and matched as lungplan-eval's TD does (half of each
adjoining step; inside the segmentation's largest 26-connected part), so the shares add up to its
TD. A band
whose missed cores are no darker than the parenchyma cannot be found by how dark its lumen is.
"""
import argparse
import json
import sys
from pathlib import Path

import nibabel as nib
import numpy as np
from scipy import ndimage as ndi

BANDS = [0.0, 0.75, 1.0, 1.25, 1.5, 2.0, 3.0, 100.0]
PARENCHYMA = range(11, 16)  # the phantoms' labels 11-15: parenchyma of the five lobes


def voxel_index(img, points_lps):
    ras = np.asarray(points_lps, float) * np.array([-1.0, -1.0, 1.0])
    inv = np.linalg.inv(img.affine)
    return np.rint(ras @ inv[:3, :3].T + inv[:3, 3]).astype(int)


def one(name, phantom, ws):
    ct_img = nib.load(phantom / "ct.nii.gz")
    ct = np.asarray(ct_img.dataobj)
    labels = np.asarray(nib.load(phantom / "truth" / "labels.nii.gz").dataobj)
    seg_img = nib.load(ws / "segmentation" / "airways.nii.gz")
    if seg_img.shape != ct.shape or not np.allclose(seg_img.affine, ct_img.affine, atol=1e-3):
        sys.exit(f"airway_depth.py: {ws}/segmentation/airways.nii.gz is not on the grid of {phantom}/ct.nii.gz")
    parts, _ = ndi.label(np.asarray(seg_img.dataobj) > 0, structure=np.ones((3, 3, 3)))
    sizes = np.bincount(parts.ravel())
    sizes[0] = 0
    seg = parts == sizes.argmax()
    del parts
    parenchyma = float(np.median(ct[np.isin(labels, list(PARENCHYMA))]))
    tree = json.loads((phantom / "truth" / "airway_tree.json").read_text())
    length, found = np.zeros(len(BANDS) - 1), np.zeros(len(BANDS) - 1)
    hu_found, hu_missed = [[] for _ in BANDS[1:]], [[] for _ in BANDS[1:]]
    for e in tree["edges"]:
        c, r = np.asarray(e["centreline"], float), np.asarray(e["radius_profile"], float)
        if len(c) < 2:
            continue
        half = 0.5 * np.linalg.norm(np.diff(c, axis=0), axis=1)
        step = np.r_[half, 0.0] + np.r_[0.0, half]
        ijk = voxel_index(ct_img, c)
        ok = np.all((ijk >= 0) & (ijk < ct.shape), axis=1)
        inside = np.zeros(len(c), bool)
        inside[ok] = seg[tuple(ijk[ok].T)]
        band = np.clip(np.digitize(r, BANDS) - 1, 0, len(BANDS) - 2)
        for i in np.nonzero(ok)[0]:
            b = band[i]
            length[b] += step[i]
            found[b] += step[i] * inside[i]
            (hu_found if inside[i] else hu_missed)[b].append(float(ct[tuple(ijk[i])]))
    rows = [f"### {name}", "", f"Parenchyma median {parenchyma:.0f} HU; truth centreline {length.sum():.0f} mm, "
            f"{found.sum() / max(length.sum(), 1e-9):.3f} of it inside the segmented lumen.", "",
            "| truth radius (mm) | truth length (mm) | inside the segmentation | core HU, found | core HU, missed |",
            "| --- | --- | --- | --- | --- |"]
    med = lambda v: f"{np.median(v):.0f} ({len(v)})" if v else "-"
    for b in range(len(BANDS) - 1):
        hi = "" if BANDS[b + 1] >= 100 else f"{BANDS[b + 1]:g}"
        rows.append(f"| {BANDS[b]:g}-{hi} | {length[b]:.0f} | {found[b] / max(length[b], 1e-9):.2f} | "
                    f"{med(hu_found[b])} | {med(hu_missed[b])} |")
    return "\n".join(rows) + "\n"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("cases", nargs="+", help="NAME=PHANTOM_DIR:WORKSPACE")
    ap.add_argument("--out", type=Path)
    args = ap.parse_args()
    parts = []
    for case in args.cases:
        name, _, dirs = case.partition("=")
        phantom, _, ws = dirs.partition(":")
        if not name or not phantom or not ws:
            sys.exit(f"airway_depth.py: '{case}' is not NAME=PHANTOM_DIR:WORKSPACE")
        parts.append(one(name, Path(phantom), Path(ws)))
        print(parts[-1], flush=True)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text("\n".join(parts))


if __name__ == "__main__":
    main()
