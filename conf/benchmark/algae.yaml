# Drifting algae blooms on the 58x38 map, 50 steps: the defaults of BenchmarkConfig (lgpmarl/config.py).
{}
