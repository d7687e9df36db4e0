# A cohort (docs/cohort.md): Med-MPD Patients 1 and 5 (../shared/data, CC BY-NC-SA 4.0; not part
# of this repository), a reachability atlas at 10 mm over every lobe, for the paper's robot and a
# thinner one (a 4 mm bronchoscope, a 150 mm needle). Seeded and stopped on iterations, with one
# thread per job, so that a run here and a run on Slurm give the same numbers.
#   build/bin/lungplan cohort configs/cohort-med-mpd.yaml            # this machine's cores
#   build/bin/lungplan cohort configs/cohort-med-mpd.yaml --slurm    # one Slurm job per step
output: ../out/cohort-med-mpd
scans:
  - id: p1
    input:
      masks:
        airways: ../../shared/data/med-mpd/Patient1/bronchialTree.nii.gz
        vessels: ../../shared/data/med-mpd/Patient1/vessels.nii.gz
        lung: ../../shared/data/med-mpd/Patient1/pleuralBoundary.nii.gz
        fissures: ../../shared/data/med-mpd/Patient1/fissures.nii.gz
    targets: {atlas: {spacing_mm: 10}}
  - id: p5
    input:
      masks:
        airways: ../../shared/data/med-mpd/Patient5/bronchialTree.nii.gz
        vessels: ../../shared/data/med-mpd/Patient5/vessels.nii.gz
        lung: ../../shared/data/med-mpd/Patient5/pleuralBoundary.nii.gz
        fissures: ../../shared/data/med-mpd/Patient5/fissures.nii.gz
    targets: {atlas: {spacing_mm: 10}}
robots:
  paper: {}
  thin: {bronchoscope_diameter_mm: 4, needle_max_length_mm: 150}
# 5000 iterations per target: about 0.03 s for a miss on Patient 5 (a time-limited run spends the
# whole limit on each miss), and 111 of the 116 targets a 1 s run with two threads finds, on a
# sample of 200 atlas targets; time_limit only bounds a run that is slow for another reason.
planner: {time_limit: 60, iteration_limit: 5000, first_only: true, seed: 1}
shard_size: 500
