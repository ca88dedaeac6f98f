# Shekel water-quality field (1-4 peaks); map and budget as BenchmarkConfig's defaults (lgpmarl/config.py).
name: wqp
