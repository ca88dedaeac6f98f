# @package _global_
# A useful run in ~10-15 minutes on a 2-core CPU.
experiment:
  name: quick
  episodes: 1200
  eval_every: 200
  eval_episodes: 50
  stop_after: null  # end the session early (time-boxed jobs); resume continues
algo:
  learning_starts: 50
  tau: 0.005
