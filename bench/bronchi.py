#!/usr/bin/python3
"""The lobar and segmental bronchi the skeleton stage names, checked against the workspace's lobes.

    /usr/bin/python3 bench/bronchi.py --workspace NAME=DIR [--workspace NAME=DIR ...] --out DIR

For each workspace (after the skeleton stage): the lobar bronchi found, the segmental bronchi found
of the 18 anatomy gives, and, per lobe named in the tree, the share of its airways' centreline
points inside the lungs that lie in the segmentation's region of that name (a lobe pair such as
"RML+RLL" holds both). The lobes come from the fissures (Med-MPD) or from the CT; the tree is named
from its topology and directions alone, so the two are independent.
Writes DIR/bronchi.json and DIR/bronchi.md.
"""

import argparse
import json
from pathlib import Path

import nibabel as nib
import numpy as np


def agreement(ws):
    tree = json.loads((ws / "skeleton/airway_tree.json").read_text())
    labels = json.loads((ws / "segmentation/labels.json").read_text())
    img = nib.load(str(ws / "segmentation/lungs.nii.gz"))
    lungs = np.asarray(img.dataobj)
    to_voxel = np.linalg.inv(img.affine)
    names = {int(k): v for k, v in labels.get("lungs", {}).items()}
    per_lobe = {}
    for e in tree["edges"]:
        lobe = e.get("lobe", "")
        if not lobe:
            continue
        p = np.asarray(e["centreline"], float)
        ras = np.c_[-p[:, 0], -p[:, 1], p[:, 2], np.ones(len(p))]
        ijk = np.rint((to_voxel @ ras.T).T[:, :3]).astype(int)
        ok = np.all((ijk >= 0) & (ijk < lungs.shape), axis=1)
        values = lungs[tuple(ijk[ok].T)]
        values = values[values > 0]
        inside = sum(lobe in names.get(int(v), "").split("+") for v in values)
        total, hit = per_lobe.get(lobe, (0, 0))
        per_lobe[lobe] = (total + len(values), hit + int(inside))
    stats = tree["stats"]
    return {
        "planning_regions": labels.get("planning_regions"),
        "regions": sorted(names.values()),
        "lobar_bronchi_found": stats.get("lobar_bronchi_found"),
        "segmental_bronchi_found": stats.get("segmental_bronchi_found"),
        "segmental": {k: v["found"] for k, v in stats["bronchi"]["segmental"].items()},
        "lobar_subtree_mm": {k: round(v["subtree_mm"], 1) for k, v in stats["bronchi"]["lobar"].items()},
        "missing": stats["bronchi"]["missing"],
        "reason": stats["bronchi"].get("reason", ""),
        "anatomical_generations": stats.get("anatomical_generations"),
        "in_named_lobe": {k: round(h / t, 3) if t else None for k, (t, h) in sorted(per_lobe.items())},
        "points_in_lungs": {k: t for k, (t, _) in sorted(per_lobe.items())},
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--workspace", action="append", required=True, help="NAME=DIR")
    ap.add_argument("--out", required=True)
    a = ap.parse_args()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    results = {}
    for item in a.workspace:
        name, _, d = item.partition("=")
        results[name] = agreement(Path(d))
    (out / "bronchi.json").write_text(json.dumps(results, indent=1) + "\n")
    lobes = ["RUL", "RML", "RLL", "LUL", "LLL"]
    rows = ["| tree | lobar bronchi | segmental (of 18) | " + " | ".join(f"{l}: segments, in lobe" for l in lobes) + " |",
            "| --- | --- | --- | " + " | ".join("---" for _ in lobes) + " |"]
    for name, r in results.items():
        cells = []
        for l in lobes:
            share = r["in_named_lobe"].get(l)
            cells.append(f"{r['segmental'].get(l, 0)}, " + (f"{100 * share:.1f} %" if share is not None else "-"))
        rows.append(f"| {name} | {r['lobar_bronchi_found']} | {r['segmental_bronchi_found']} | " + " | ".join(cells) + " |")
    (out / "bronchi.md").write_text("\n".join(rows) + "\n")
    print("\n".join(rows))


if __name__ == "__main__":
    main()
