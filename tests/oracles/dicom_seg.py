#!/usr/bin/python3
"""A DICOM SEG read back with pydicom, independently of DCMTK, and compared with NIfTI masks.

    dicom_seg.py SEG SERIES_DIR WORKSPACE

Reads SEG (binary, one segment per frame group), places each frame by its Image Position
(Patient) on the grid of WORKSPACE/segmentation/lungs.nii.gz, and compares every segment voxel
for voxel with the mask it came from (by its label: a lung or lobe name from labels.json is
that label of lungs.nii.gz, "airways" airways.nii.gz, "pulmonary vessels" vessels.nii.gz, and
the nodule segments together the nonzero voxels of nodules.nii.gz). Checks that every frame's
source image is a SOP instance of SERIES_DIR's series and that the SEG shares its study, frame of
reference and patient. Prints one JSON object; exit 0 when everything matches, 1 otherwise.
"""

import json
import sys
from pathlib import Path

import nibabel as nib
import numpy as np
import pydicom


def main():
    seg_path, series_dir, ws = Path(sys.argv[1]), Path(sys.argv[2]), Path(sys.argv[3])
    seg = pydicom.dcmread(seg_path)
    problems = []

    sources = {}
    for f in sorted(series_dir.rglob("*")):
        if f.is_file():
            try:
                d = pydicom.dcmread(f, stop_before_pixels=True)
            except Exception:
                continue
            if getattr(d, "SeriesInstanceUID", None) == seg.ReferencedSeriesSequence[0].SeriesInstanceUID:
                sources[d.SOPInstanceUID] = d
    if not sources:
        problems.append("no file of the referenced series in " + str(series_dir))
    first = next(iter(sources.values())) if sources else None
    if first is not None:
        for key in ("StudyInstanceUID", "FrameOfReferenceUID", "PatientID"):
            if getattr(seg, key, None) != getattr(first, key, None):
                problems.append(f"{key} differs from the source series'")
    if seg.SOPClassUID != "1.2.840.10008.5.1.4.1.1.66.4":
        problems.append("not a Segmentation Storage object: " + str(seg.SOPClassUID))
    referenced = {i.ReferencedSOPInstanceUID for i in seg.ReferencedSeriesSequence[0].ReferencedInstanceSequence}
    if not referenced <= set(sources):
        problems.append(f"{len(referenced - set(sources))} referenced instances are not in the series")

    lungs_img = nib.load(ws / "segmentation/lungs.nii.gz")
    shape = lungs_img.shape
    # NIfTI's affine is RAS; DICOM's patient coordinates LPS.
    lps_from_ras = np.diag([-1.0, -1.0, 1.0, 1.0])
    to_index = np.linalg.inv(lps_from_ras @ lungs_img.affine)

    frames = seg.pixel_array.reshape(-1, seg.Rows, seg.Columns)
    number_label = {s.SegmentNumber: s.SegmentLabel for s in seg.SegmentSequence}
    volumes = {label: np.zeros(shape, dtype=bool) for label in number_label.values()}
    for i, fg in enumerate(seg.PerFrameFunctionalGroupsSequence):
        number = fg.SegmentIdentificationSequence[0].ReferencedSegmentNumber
        ipp = np.array([float(v) for v in fg.PlanePositionSequence[0].ImagePositionPatient] + [1.0])
        ijk = to_index @ ipp
        if np.abs(ijk[:2]).max() > 0.01 or abs(ijk[2] - round(ijk[2])) > 0.01:
            problems.append(f"frame {i + 1} is not on a slice of the masks' grid: {ijk[:3]}")
            continue
        k = int(round(ijk[2]))
        src = fg.DerivationImageSequence[0].SourceImageSequence[0].ReferencedSOPInstanceUID
        if src not in sources:
            problems.append(f"frame {i + 1}: source {src} is not in the series")
        elif first is not None:
            # The source slice lies where the frame does.
            pos = np.array([float(v) for v in sources[src].ImagePositionPatient])
            if np.abs(pos - ipp[:3]).max() > 0.01:
                problems.append(f"frame {i + 1}: its source slice lies elsewhere")
        # Frame rows run along the masks' j (y), columns along i (x).
        volumes[number_label[number]][:, :, k] |= frames[i].T.astype(bool)

    names = json.loads((ws / "segmentation/labels.json").read_text())["lungs"]
    lungs = np.asarray(lungs_img.dataobj)

    def mask(name):
        return np.asarray(nib.load(ws / "segmentation" / name).dataobj) != 0

    expected = {name: lungs == int(value) for value, name in names.items()}
    expected["airways"] = mask("airways.nii.gz")
    expected["pulmonary vessels"] = mask("vessels.nii.gz")
    compared = {}
    nodules = np.zeros(shape, dtype=bool)
    for label, vol in volumes.items():
        if label.startswith("nodule ") or label == "other lesions":
            nodules |= vol
            continue
        if label not in expected:
            problems.append("a segment no mask explains: " + label)
            continue
        diff = int(np.count_nonzero(vol != expected[label]))
        compared[label] = {"voxels": int(np.count_nonzero(vol)), "differing": diff}
        if diff:
            problems.append(f"segment {label}: {diff} voxels differ from its mask")
    if (ws / "segmentation/nodules.nii.gz").exists():
        diff = int(np.count_nonzero(nodules != mask("nodules.nii.gz")))
        compared["nodules (all)"] = {"voxels": int(np.count_nonzero(nodules)), "differing": diff}
        if diff:
            problems.append(f"nodule segments: {diff} voxels differ from nodules.nii.gz")
    for label, want in expected.items():
        if label not in volumes and np.any(want):
            problems.append("a nonempty mask has no segment: " + label)

    print(json.dumps({"segments": compared, "frames": len(frames), "problems": problems}))
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
