# @package _global_
# Under a minute: exercises collection, learning, evaluation and checkpoints.
experiment:
  name: smoke
  episodes: 8
  eval_every: 4
  eval_episodes: 4
algo:
  num_envs: 4
  learning_starts: 2
  buffer_size: 5000
  batch_size: 16
benchmark:
  max_steps: 10
logger:
  progress: false
