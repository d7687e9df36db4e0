#!/usr/bin/python3
"""How much of the expert's vessels the obstacles of a CT's workspace cover, by vessel radius.

    /usr/bin/python3 bench/vessel_recall.py --truth ../shared/data/med-mpd/Patient5 --workspace WS [--json OUT]

The expert vessel mask's local radius at each voxel is the largest distance to its outside (EDT,
mm) within 1.5 mm of it (the radius of the vessel it lies in, near its axis or at its wall). For
radius bins from 1, 1.5 and 3 mm, recall is the share of those expert voxels that the workspace
holds as a large vessel (obstacle code 2), and as any vessel-like obstacle the needle must avoid
(codes 2 and 5, soft tissue the CT shows no mask holds). Precision is the share of the workspace's
voxels (code 2, and codes 2 and 5) that lie within one voxel of an expert vessel voxel. The
workspace's grid is the CT's (the render widens the masks' grid); voxels are matched in world
coordinates. Prints one JSON object.
"""
import argparse
import json
import sys

import nibabel as nib
import numpy as np
from scipy import ndimage


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--truth", required=True)
    ap.add_argument("--workspace", required=True)
    ap.add_argument("--json")
    a = ap.parse_args()
    tv = nib.load(f"{a.truth}/vessels.nii.gz")
    truth = np.asarray(tv.dataobj) > 0
    lung = np.asarray(nib.load(f"{a.truth}/pleuralBoundary.nii.gz").dataobj) > 0
    spacing = np.abs(np.diag(tv.affine)[:3])
    edt = ndimage.distance_transform_edt(truth, sampling=spacing)
    win = [max(1, int(round(1.5 / s))) * 2 + 1 for s in spacing]
    radius = ndimage.maximum_filter(edt, size=win) * truth
    ob = nib.load(f"{a.workspace}/segmentation/obstacles.nii.gz")
    obs = np.asarray(ob.dataobj)
    # The workspace's voxel under each expert voxel (world coordinates through both affines).
    to_ws = np.linalg.inv(ob.affine) @ tv.affine
    idx = np.argwhere(truth)
    ijk = np.rint(nib.affines.apply_affine(to_ws, idx)).astype(int)
    inside = np.all((ijk >= 0) & (ijk < np.array(obs.shape)), axis=1)
    codes = np.zeros(len(idx), np.uint8)
    codes[inside] = obs[tuple(ijk[inside].T)]
    r = radius[tuple(idx.T)]
    in_lung = lung[tuple(idx.T)]
    out = {"workspace": a.workspace, "recall": {}}
    for lo in (1.0, 1.5, 3.0):
        sel = (r >= lo) & in_lung
        n = int(sel.sum())
        out["recall"][f"r>={lo}"] = {
            "voxels": n,
            "large_vessel": float(np.mean(codes[sel] == 2)) if n else None,
            "vessel_or_unmasked": float(np.mean((codes[sel] == 2) | (codes[sel] == 5))) if n else None}
    # Precision: the workspace's vessel voxels near an expert vessel voxel (one voxel of the truth's).
    near = ndimage.binary_dilation(truth, iterations=1)
    to_truth = np.linalg.inv(tv.affine) @ ob.affine
    for name, sel in (("large_vessel", obs == 2), ("vessel_or_unmasked", (obs == 2) | (obs == 5))):
        w = np.argwhere(sel)
        t = np.rint(nib.affines.apply_affine(to_truth, w)).astype(int)
        ok = np.all((t >= 0) & (t < np.array(truth.shape)), axis=1)
        hit = np.zeros(len(w), bool)
        hit[ok] = near[tuple(t[ok].T)]
        out.setdefault("precision", {})[name] = float(hit.mean()) if len(w) else None
    text = json.dumps(out, indent=1)
    if a.json:
        open(a.json, "w").write(text + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
