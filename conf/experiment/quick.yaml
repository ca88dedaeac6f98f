# @package _global_
# A useful run in ~15 minutes on a 2-core CPU: fewer missions, so faster learning rates and
# 3-step targets (README, "Learning").
experiment:
  name: quick
  episodes: 1200
  eval_every: 200
  eval_episodes: 50
  stop_after: null  # end the session early (time-boxed jobs); resume continues
algo:
  learning_starts: 50
  lr: 5.0e-4
  tau: 0.005
  n_steps: 3
