# @package _global_
# The old name of experiment=long (the shipped policies were trained under it): the same settings,
# and train.py prints a notice.
defaults:
  - long
experiment:
  name: grid
