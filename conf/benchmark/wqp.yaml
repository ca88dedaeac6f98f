defaults:
  - benchmark_schema
name: wqp       # Shekel water-quality field, 1-4 peaks
map: 58x38      # navigation map (shipped name or csv path)
max_steps: 50   # distance budget 100 px at 2 px per step
