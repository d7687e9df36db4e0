#!/usr/bin/python3
"""Oracle: scikit-image's skeletonize (Lee 1994) of masks, on the array indexed [k][j][i].

Usage: skeletonize.py [--time] MASK.nii.gz OUT.nii.gz [MASK2 OUT2 ...]
With --time, prints the seconds skeletonize took for each pair.
"""
import sys
import time

import nibabel as nib
import numpy as np
from skimage.morphology import skeletonize

args = [a for a in sys.argv[1:] if a != "--time"]
for src, dst in zip(args[0::2], args[1::2]):
    img = nib.load(src)
    mask = (np.asanyarray(img.dataobj) != 0).astype(np.uint8)
    kji = np.ascontiguousarray(mask.transpose(2, 1, 0))
    t = time.perf_counter()
    skel = skeletonize(kji)
    elapsed = time.perf_counter() - t
    out = (skel.transpose(2, 1, 0) != 0).astype(np.uint8)
    nib.save(nib.Nifti1Image(out, img.affine), dst)
    if "--time" in sys.argv:
        print(f"{elapsed:.4f}")
