# @package _global_
# A useful run in ~13 minutes of training on a 2-core CPU: 2 000 missions (a fifth of the paper's),
# so faster learning rates and 3-step targets (docs/method.md, "Components", describes the learner;
# docs/changelog.md#learning-history, what this preset gave).
experiment:
  name: quick
  episodes: 2000
algo:
  learning_starts: 50
  lr: 5.0e-4
  tau: 0.005
  n_steps: 3
