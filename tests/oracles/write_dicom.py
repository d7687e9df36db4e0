#!/usr/bin/python3
"""A NIfTI CT (HU) written as a DICOM CT series, one file per axial slice, with pydicom: what a
scanner's archive hands over, for tests that need a DICOM folder without the real data.

    /usr/bin/python3 tests/oracles/write_dicom.py CT.nii.gz OUT_DIR [--patient-name N] [--patient-id I]
        [--birth-date YYYYMMDD] [--study-date YYYYMMDD] [--accession A] [--max-files K]

The geometry is the NIfTI's (its affine, RAS, turned to DICOM's LPS); pixels are int16 HU
(rescale slope 1, intercept 0). The patient and study fields are the ones given (defaults are
plainly fake). --max-files writes only the first K slices (a small corpus for the fuzzer).
"""

import argparse
import sys
from pathlib import Path

import nibabel as nib
import numpy as np
import pydicom
from pydicom.dataset import Dataset, FileMetaDataset
from pydicom.uid import CTImageStorage, ExplicitVRLittleEndian, generate_uid


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("nifti")
    ap.add_argument("out")
    ap.add_argument("--patient-name", default="Test^Phantom")
    ap.add_argument("--patient-id", default="PHANTOM-1")
    ap.add_argument("--birth-date", default="")
    ap.add_argument("--study-date", default="20260101")
    ap.add_argument("--accession", default="")
    ap.add_argument("--max-files", type=int, default=0)
    a = ap.parse_args()
    img = nib.load(a.nifti)
    vol = np.asarray(img.dataobj)
    affine = np.diag([-1.0, -1.0, 1.0, 1.0]) @ img.affine  # RAS -> LPS
    cols = affine[:3, 0] / np.linalg.norm(affine[:3, 0])  # along i: a row's pixels (DICOM columns)
    rows = affine[:3, 1] / np.linalg.norm(affine[:3, 1])  # along j: down the image (DICOM rows)
    sx, sy, sz = (float(np.linalg.norm(affine[:3, c])) for c in range(3))
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    study, series, frame = generate_uid(), generate_uid(), generate_uid()
    count = vol.shape[2] if a.max_files <= 0 else min(a.max_files, vol.shape[2])
    for k in range(count):
        meta = FileMetaDataset()
        meta.MediaStorageSOPClassUID = CTImageStorage
        meta.MediaStorageSOPInstanceUID = generate_uid()
        meta.TransferSyntaxUID = ExplicitVRLittleEndian
        ds = Dataset()
        ds.file_meta = meta
        ds.SOPClassUID, ds.SOPInstanceUID = CTImageStorage, meta.MediaStorageSOPInstanceUID
        ds.PatientName, ds.PatientID = a.patient_name, a.patient_id
        ds.PatientBirthDate, ds.PatientSex = a.birth_date, "O"
        ds.StudyDate = ds.SeriesDate = ds.ContentDate = a.study_date
        ds.StudyTime = ds.SeriesTime = "120000"
        ds.AccessionNumber, ds.ReferringPhysicianName, ds.StudyID = a.accession, "", "1"
        ds.StudyInstanceUID, ds.SeriesInstanceUID, ds.FrameOfReferenceUID = study, series, frame
        ds.Modality, ds.Manufacturer, ds.SeriesNumber, ds.InstanceNumber = "CT", "lungplan tests", 1, k + 1
        ds.SeriesDescription, ds.ConvolutionKernel, ds.KVP = "PHANTOM CHEST", "STANDARD", "120"
        ds.ImageType = ["ORIGINAL", "PRIMARY", "AXIAL"]
        ds.PositionReferenceIndicator = ""
        ds.ImagePositionPatient = [float(x) for x in (affine @ np.array([0, 0, k, 1.0]))[:3]]
        ds.ImageOrientationPatient = [float(x) for x in list(cols) + list(rows)]
        ds.PixelSpacing = [sy, sx]  # row spacing (between rows, along j), column spacing (along i)
        ds.SliceThickness = sz
        ds.SliceLocation = ds.ImagePositionPatient[2]
        ds.SamplesPerPixel, ds.PhotometricInterpretation = 1, "MONOCHROME2"
        ds.Rows, ds.Columns = int(vol.shape[1]), int(vol.shape[0])
        ds.BitsAllocated, ds.BitsStored, ds.HighBit, ds.PixelRepresentation = 16, 16, 15, 1
        ds.RescaleIntercept, ds.RescaleSlope, ds.RescaleType = 0, 1, "HU"
        ds.PixelData = np.ascontiguousarray(vol[:, :, k].T.astype("<i2")).tobytes()
        ds.is_little_endian, ds.is_implicit_VR = True, False
        pydicom.dcmwrite(out / f"slice-{k:04d}.dcm", ds, write_like_original=False)
    print(f"{count} slices into {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
