# @package _global_
# One policy for any lake and any fleet: every batch of missions on one of 256 generated lakes
# (benchmark.map=random, at the paper's proportions), with 1 to 5 vehicles and 0.5 to 1.5 times the
# budget, seen through the window view with the budget left; the learner of experiment=long.
# Held-out lakes: generated:<seed> for seeds below lakes.first_seed (docs/lake.md).
defaults:
  - override /observation: window
  - override /model: window
experiment:
  name: generalist
  episodes: 16000
benchmark:
  map: random
  scale: auto
  scenario: open
observation:
  budget: true
algo:
  learning_starts: 50
  lr: 5.0e-4
  tau: 0.005
  n_steps: 3
  buffer_size: 300000
