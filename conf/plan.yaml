# lgpmarl planner: `python plan.py policy=policies/algae_paper_n3_mu_s0.pt samples=log.csv out=plan`.
#   Every key, its default and its range are defined once, in lgpmarl/config.py (PlanConfig).
defaults:
  - plan_schema
  - override hydra/job_logging: disabled   # a planner call leaves nothing but its outputs
  - override hydra/hydra_logging: disabled
  - _self_

hydra:
  run:
    dir: .
  output_subdir: null
  job:
    chdir: false
