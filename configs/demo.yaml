# The built-in default: a synthetic chest CT (the phantom) through every stage. Targets are
# the phantom's nodules.
workspace: ../out/demo
input:
  phantom:
    seed: 1
planner:
  # Seconds per nodule. The first plan comes within 20 ms; in the anytime time after it the cost
  # falls by 1-12 % in the first second and by at most 1 % from 1 s to 10 s (docs/planner.md).
  time_limit: 1
