workspace: ws
input:
  phantom: {seed: 3, preset: small}
planner:
  time_limit: 1
  tube_region: vessels
  first_only: true
targets:
  points: [[1, 2, 3]]
  frame: RAS
robot:
  needle_max_length_mm: 150
