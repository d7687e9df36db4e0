#!/usr/bin/python3
"""Oracle: scipy's exact EDT of a mask (distance to the nearest nonzero voxel), as float32 NIfTI.

Usage: edt.py MASK.nii.gz OUT.nii.gz
"""
import sys

import nibabel as nib
import numpy as np
from scipy import ndimage

img = nib.load(sys.argv[1])
mask = np.asanyarray(img.dataobj) != 0
# float64: scipy computes in the sampling's precision, and float32 zooms give wrong distances
spacing = np.asarray(img.header.get_zooms()[:3], dtype=np.float64)
dist = ndimage.distance_transform_edt(~mask, sampling=spacing).astype(np.float32)
out = nib.Nifti1Image(dist, img.affine)  # float32 header (the mask's would quantize)
out.header.set_zooms(img.header.get_zooms()[:3])
nib.save(out, sys.argv[2])
