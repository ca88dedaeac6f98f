# The local GPs with the closed-form batched solver: GPConfig's defaults (lgpmarl/config.py).
{}
