# Med-MPD Patient5 with a thinner robot (the cohort issue's variant: a 4 mm bronchoscope, which
# enters lobar and segmental bronchi, and a 150 mm needle), for bench/experiments.py backward_thin.
workspace: ../out/med-mpd-p5-thin
input:
  masks:
    airways: ../../shared/data/med-mpd/Patient5/bronchialTree.nii.gz
    vessels: ../../shared/data/med-mpd/Patient5/vessels.nii.gz
    lung: ../../shared/data/med-mpd/Patient5/pleuralBoundary.nii.gz
    fissures: ../../shared/data/med-mpd/Patient5/fissures.nii.gz
    nodules: ../../shared/data/med-mpd/Patient5/nodule.nii.gz
planner:
  time_limit: 10
robot:
  bronchoscope_diameter_mm: 4
  needle_max_length_mm: 150
