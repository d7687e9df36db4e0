#!/usr/bin/python3
"""A chest CT rendered from a Med-MPD lung's expert masks, for timing the segmentation on a
real lung's size and anatomy (issue 22's 60 s goal on Patient 5).

    /usr/bin/python3 bench/render_ct.py PATIENT_DIR OUT.nii.gz [--noise-hu 25] [--seed 1]

PATIENT_DIR holds pleuralBoundary, bronchialTree, vessels, fissures and nodule .nii.gz on one
grid. Intensities (HU): air outside the body -1000; soft tissue of the chest wall and the
mediastinum 40 inside an elliptic body 25 mm (lateral) and 35 mm (front and back) beyond the
lungs in every slice, with a 400 HU vertebra behind the mediastinum; parenchyma -850; airway
lumen -1000 with a wall of 40 HU whose thickness is a fifth of the local lumen radius (at least
0.6 mm); vessels 40; fissures -750; nodules 20. The trachea above the lungs runs through the
body to the top slice. Then a Gaussian scanner blur (sigma 0.6 mm) and Gaussian noise. This is
a timing input, not a realism study: the mask-rendering mode of issue 20 is the place for that.
"""

import argparse
import sys
from pathlib import Path

import nibabel as nib
import numpy as np
from scipy import ndimage


def die(msg, code=2):
    print(f"render_ct.py: {msg}", file=sys.stderr)
    sys.exit(code)


def mask(d, name, shape):
    p = d / f"{name}.nii.gz"
    if not p.exists():
        die(f"{d}: no {p.name}", 3)
    m = np.asarray(nib.load(str(p)).dataobj) > 0
    if m.shape != shape:
        die(f"{p}: grid {m.shape} differs from pleuralBoundary's {shape}", 3)
    return m


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("patient", type=Path)
    ap.add_argument("out", type=Path)
    ap.add_argument("--noise-hu", type=float, default=25.0)
    ap.add_argument("--seed", type=int, default=1)
    a = ap.parse_args()
    ref = a.patient / "pleuralBoundary.nii.gz"
    if not ref.exists():
        die(f"{a.patient}: no pleuralBoundary.nii.gz", 3)
    img = nib.load(str(ref))  # RAS: +j anterior, +k superior
    if nib.aff2axcodes(img.affine) != ("R", "A", "S"):
        die(f"{ref}: the renderer expects RAS-ordered masks", 3)
    lung = np.asarray(img.dataobj) > 0
    shape = lung.shape
    sp = np.array(img.header.get_zooms()[:3], dtype=float)
    airway = mask(a.patient, "bronchialTree", shape)

    ct = np.full(shape, -1000, dtype=np.float32)
    # The body: per axial slice an ellipse round the lungs' (and trachea's) extent in that slice.
    inside = lung | airway
    zs = np.nonzero(inside.any(axis=(0, 1)))[0]
    ii, jj = np.meshgrid(np.arange(shape[0]), np.arange(shape[1]), indexing="ij")
    z_top = zs.max()
    for k in range(zs.min(), shape[2]):
        sl = inside[:, :, min(k, z_top)]
        if not sl.any():
            continue
        xs, ys = np.nonzero(sl)
        if k > z_top or not lung[:, :, k].any():
            # Above the lungs: the neck, round the trachea.
            xs, ys = np.nonzero(airway[:, :, min(k, z_top)] | (lung[:, :, min(k, z_top)]))
        cx, cy = (xs.min() + xs.max()) / 2, (ys.min() + ys.max()) / 2
        rx = (xs.max() - xs.min()) / 2 + 25.0 / sp[0]
        ry = (ys.max() - ys.min()) / 2 + 35.0 / sp[1]
        body = ((ii - cx) / rx) ** 2 + ((jj - cy) / ry) ** 2 <= 1.0
        ct[:, :, k][body] = 40.0
        # A vertebra behind the lungs' centre (posterior is -j in RAS).
        back = ys.min() + 12.0 / sp[1]
        spine = ((ii - cx) / (15.0 / sp[0])) ** 2 + ((jj - back) / (12.0 / sp[1])) ** 2 <= 1.0
        ct[:, :, k][spine & body] = 400.0
    for k in range(0, zs.min()):
        ct[:, :, k] = ct[:, :, zs.min()]
    ct[lung] = -850.0
    vessels = mask(a.patient, "vessels", shape)
    ct[vessels & lung] = 40.0
    ct[mask(a.patient, "fissures", shape) & lung & ~vessels] = -750.0
    ct[mask(a.patient, "nodule", shape)] = 20.0
    # Airway walls: a shell of a fifth of the nearest lumen's radius, at least 0.6 mm.
    radius = ndimage.grey_dilation(ndimage.distance_transform_edt(airway, sampling=sp).astype(np.float32), size=5)
    dist, idx = ndimage.distance_transform_edt(~airway, sampling=sp, return_indices=True)
    near_r = radius[idx[0], idx[1], idx[2]]
    del idx
    wall = (~airway) & (dist <= np.maximum(0.6, 0.2 * near_r))
    ct[wall] = 40.0
    ct[airway] = -1000.0
    del dist, near_r, wall, radius
    ct = ndimage.gaussian_filter(ct, sigma=0.6 / sp)
    rng = np.random.default_rng(a.seed)
    ct += rng.normal(0.0, a.noise_hu, size=shape).astype(np.float32)
    out = nib.Nifti1Image(np.clip(np.rint(ct), -1024, 3071).astype(np.int16), img.affine)
    out.header.set_xyzt_units("mm")
    a.out.parent.mkdir(parents=True, exist_ok=True)
    nib.save(out, str(a.out))
    print(f"render_ct.py: {a.out}: {shape[0]} x {shape[1]} x {shape[2]} voxels of "
          f"{sp[0]:.3f} x {sp[1]:.3f} x {sp[2]:.3f} mm", file=sys.stderr)


if __name__ == "__main__":
    main()
