defaults:
  - benchmark_schema
name: algae     # drifting algae blooms
map: 58x38      # navigation map (shipped name or csv path)
max_steps: 50   # distance budget 100 px at 2 px per step
