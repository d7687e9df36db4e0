# The built-in default: a synthetic chest CT (the phantom) through every stage. Targets are
# the phantom's nodules.
workspace: ../out/demo
input:
  phantom:
    seed: 1
planner:
  time_limit: 10
