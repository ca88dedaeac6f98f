# @package _global_
# The shipped policies (policies/): the paper's 10 000 missions with the learner of
# experiment=quick (faster learning rate and target updates, 3-step targets), ~50-90 min here.
experiment:
  name: long
algo:
  learning_starts: 50
  lr: 5.0e-4
  tau: 0.005
  n_steps: 3
