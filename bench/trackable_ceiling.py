#!/usr/bin/python3
"""How much of the truth's airway length a tracker could still find: an oracle's ceiling.

    /usr/bin/python3 bench/trackable_ceiling.py --phantom RENDER --workspace WS \\
        [--threshold HU] [--min-radius 0.75] [--out result.json]

RENDER is a lungplan-phantom --from-masks folder (ct.nii.gz, truth/airway_tree.json), WS a
workspace segmented from its CT. For every truth branch of at least --min-radius mm, each
centreline point is called covered (its voxel is in the largest 26-connected part of WS's airway
mask, as lungplan-eval counts TD), or else visible or not: visible when the tip tracker's own contrast (the median of a ring
around a disc less the disc's mean, the darkest disc of a 3 x 3 search 0.4 mm apart; the disc half
the branch's radius and at least 0.45 mm; the ring from 0.6 to 1.6 mm outside it), taken on the
truth's centreline and averaged over 1.5 mm each way, is at least --threshold (default: the
tracking threshold the segmentation used, from WS's manifest). The oracle knows where every
branch runs. Its ceiling adds every visible point to the covered ones; its trackable ceiling only
those in runs of visible points at least 3 mm long (a track needs one 3 mm window of lumen to
start or go on). Prints one line and writes the figures as JSON with --out.
"""
import argparse
import json
import sys
from pathlib import Path

import nibabel as nib
import numpy as np
from scipy.ndimage import label, map_coordinates

ANGLES = 2 * np.pi * np.arange(12) / 12
SEARCH_MM = 0.4
WINDOW_HALF_MM = 1.5
RUN_MM = 3.0


def lps_to_index(affine_inv, points):
    """Voxel (continuous) indices of LPS world points, for a NIfTI whose affine is RAS."""
    ras = np.atleast_2d(points) * np.array([-1.0, -1.0, 1.0])
    return (np.c_[ras, np.ones(len(ras))] @ affine_inv.T)[:, :3]


def plane(d):
    a = np.array([1.0, 0, 0]) if abs(d[0]) < 0.9 else np.array([0, 1.0, 0])
    u = np.cross(d, a)
    u /= np.linalg.norm(u)
    return u, np.cross(d, u)


def contrast(sample, q, d, radius):
    """The tracker's disc-ring contrast at q across direction d (its darkest disc of a search)."""
    u, v = plane(d)
    circle = np.cos(ANGLES)[:, None] * u + np.sin(ANGLES)[:, None] * v
    offsets = [a * u + b * v for a in (-SEARCH_MM, 0, SEARCH_MM) for b in (-SEARCH_MM, 0, SEARCH_MM)]
    centres = np.array([q + o for o in offsets])
    discs = np.concatenate([centres[:, None, :]] + [centres[:, None, :] + radius * f * circle[None] for f in (0.5, 1.0)],
                           axis=1)
    means = sample(discs.reshape(-1, 3)).reshape(len(centres), -1).mean(axis=1)
    best = int(np.argmin(means))
    ring = np.concatenate([centres[best] + (radius + 0.6 + 0.5 * r) * circle for r in range(3)])
    values = np.sort(sample(ring))
    return values[len(values) // 2] - means[best]


def branch_points(edge):
    c = np.asarray(edge["centreline"], dtype=float)
    steps = np.linalg.norm(np.diff(c, axis=0), axis=1)
    along = np.r_[0.0, np.cumsum(steps)]
    weights = np.r_[steps, 0.0] / 2 + np.r_[0.0, steps] / 2  # as lungplan-eval weighs them
    radii = list(edge.get("radius_profile") or [])
    radii = np.array([radii[i] if i < len(radii) else edge["radius_mm"] for i in range(len(c))])
    return c, along, weights, radii


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--phantom", type=Path, required=True)
    ap.add_argument("--workspace", type=Path, required=True)
    ap.add_argument("--threshold", type=float)
    ap.add_argument("--min-radius", type=float, default=0.75)
    ap.add_argument("--out", type=Path)
    args = ap.parse_args()
    ct_file, tree_file = args.phantom / "ct.nii.gz", args.phantom / "truth" / "airway_tree.json"
    mask_file, manifest = args.workspace / "segmentation" / "airways.nii.gz", args.workspace / "segmentation" / "manifest.json"
    for f in (ct_file, tree_file, mask_file, manifest):
        if not f.exists():
            sys.exit(f"trackable_ceiling.py: '{f}' is missing")
    threshold = args.threshold
    if threshold is None:
        threshold = json.loads(manifest.read_text())["report"]["airway_tracking"]["min_contrast_hu"]
    img = nib.load(str(ct_file))
    ct = np.asarray(img.dataobj, dtype=np.float32)
    ct_inv = np.linalg.inv(img.affine)
    seg_img = nib.load(str(mask_file))
    seg, seg_inv = np.asarray(seg_img.dataobj) > 0, np.linalg.inv(seg_img.affine)
    parts, n = label(seg, structure=np.ones((3, 3, 3)))  # lungplan-eval keeps the largest part
    if n > 1:
        seg = parts == 1 + int(np.argmax(np.bincount(parts.ravel())[1:]))
        del parts

    def sample(points):
        return map_coordinates(ct, lps_to_index(ct_inv, points).T, order=1)

    covered = visible = hidden = trackable = 0.0
    for edge in json.loads(tree_file.read_text())["edges"]:
        if edge["radius_mm"] < args.min_radius or len(edge["centreline"]) < 2:
            continue
        c, along, w, radii = branch_points(edge)
        h = np.rint(lps_to_index(seg_inv, c)).astype(int)
        h = np.clip(h, 0, np.array(seg.shape) - 1)
        inside = seg[h[:, 0], h[:, 1], h[:, 2]]
        own = np.zeros(len(c))
        for i in range(len(c)):
            d = c[min(i + 1, len(c) - 1)] - c[max(i - 1, 0)]
            own[i] = contrast(sample, c[i], d / (np.linalg.norm(d) + 1e-12), max(0.45, 0.5 * radii[i]))
        window = np.array([own[np.abs(along - along[i]) <= WINDOW_HALF_MM].mean() for i in range(len(c))])
        shows = ~inside & (window >= threshold)
        covered += w[inside].sum()
        visible += w[shows].sum()
        hidden += w[~inside & ~shows].sum()
        i = 0
        while i < len(c):  # runs of visible, uncovered points
            if not shows[i]:
                i += 1
                continue
            j = i
            while j + 1 < len(c) and shows[j + 1]:
                j += 1
            if along[j] - along[i] >= RUN_MM:
                trackable += w[i:j + 1].sum()
            i = j + 1
    total = covered + visible + hidden
    out = {"threshold_hu": threshold, "min_radius_mm": args.min_radius, "length_mm": total,
           "covered": covered / total, "visible_uncovered": visible / total, "no_lumen": hidden / total,
           "ceiling": (covered + visible) / total, "trackable_ceiling": (covered + trackable) / total}
    print(f"r >= {args.min_radius} mm, threshold {threshold:.1f} HU: covered {out['covered']:.3f}, "
          f"visible but uncovered {out['visible_uncovered']:.3f}, no lumen {out['no_lumen']:.3f}; "
          f"ceiling {out['ceiling']:.3f}, trackable ceiling {out['trackable_ceiling']:.3f}")
    if args.out:
        args.out.write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
