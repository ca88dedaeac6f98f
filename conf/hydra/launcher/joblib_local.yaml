# Parallel local runs: `python train.py -m hydra/launcher=joblib_local agents=1,2,3`.
defaults:
  - joblib
n_jobs: 2        # parallel runs (each uses its own cores: keep n_jobs * torch threads <= cores)
