#!/usr/bin/python3
"""One DICOM slice rewritten (pydicom) as scanners or broken files differ from
tests/oracles/write_dicom.py's plain int16 slices, for the DICOM reader's tests.

    /usr/bin/python3 tests/oracles/vary_dicom.py FILE KIND

Kinds that keep the HU (the reader must give the same volume):
  rescaled     stored values (HU + 1024) / 2 as uint16, rescale slope 2, intercept -1024
               (HU must be even: the test's values are)
  packed12     12 stored bits of 16, two's complement, high bit 11, the bits above it set to
               junk (a reader must mask them)
  bigendian    Explicit VR Big Endian (retired, still in archives)
Kinds that break it (the reader must refuse it, naming the file):
  samples5     SamplesPerPixel 5 (Debian's GDCM aborted the process on it)
  bits12       BitsAllocated 12
  short        pixel data half as long as the size needs
  frames3      NumberOfFrames 3
"""

import sys

import numpy as np
import pydicom
from pydicom.uid import ExplicitVRBigEndian


def main():
    path, kind = sys.argv[1], sys.argv[2]
    ds = pydicom.dcmread(path)
    hu = np.frombuffer(ds.PixelData, dtype="<i2").astype(np.int32)
    if kind == "rescaled":
        if np.any(hu % 2):
            sys.exit("rescaled needs even HU")
        ds.PixelRepresentation = 0
        ds.RescaleSlope, ds.RescaleIntercept = 2, -1024
        ds.PixelData = ((hu + 1024) // 2).astype("<u2").tobytes()
    elif kind == "packed12":
        if hu.min() < -2048 or hu.max() > 2047:
            sys.exit("packed12 needs HU in -2048..2047")
        ds.BitsStored, ds.HighBit = 12, 11
        raw = (hu & 0x0FFF) | 0xA000  # junk above the high bit
        ds.PixelData = raw.astype("<u2").tobytes()
    elif kind == "bigendian":
        ds.file_meta.TransferSyntaxUID = ExplicitVRBigEndian
        ds.PixelData = hu.astype(">i2").tobytes()
        ds.is_little_endian, ds.is_implicit_VR = False, False
    elif kind == "samples5":
        ds.SamplesPerPixel = 5
    elif kind == "bits12":
        ds.BitsAllocated = 12
    elif kind == "short":
        ds.PixelData = ds.PixelData[: len(ds.PixelData) // 2]
    elif kind == "frames3":
        ds.NumberOfFrames = 3
    else:
        sys.exit(f"unknown kind {kind}")
    pydicom.dcmwrite(path, ds, write_like_original=False)
    return 0


if __name__ == "__main__":
    sys.exit(main())
