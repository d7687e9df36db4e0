# The RICORD chest CT (../shared/data, CC BY-NC 4.0; not part of this repository): segmentation,
# skeleton and reach. Add targets (targets.file or targets.points) to plan.
workspace: ../out/ricord
input:
  ct: ../../shared/data/ricord-chest-ct/dicom
