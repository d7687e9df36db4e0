# Med-MPD Patient5 (../shared/data, CC BY-NC-SA 4.0; not part of this repository): the
# existing masks imported, then skeleton, reach, plans to the nodule and export.
workspace: ../out/med-mpd-p5
input:
  masks:
    airways: ../../shared/data/med-mpd/Patient5/bronchialTree.nii.gz
    vessels: ../../shared/data/med-mpd/Patient5/vessels.nii.gz
    lung: ../../shared/data/med-mpd/Patient5/pleuralBoundary.nii.gz
    fissures: ../../shared/data/med-mpd/Patient5/fissures.nii.gz
    nodules: ../../shared/data/med-mpd/Patient5/nodule.nii.gz
planner:
  time_limit: 10
