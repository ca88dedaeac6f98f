# @package _global_
# The paper's training: 10 000 missions, evaluation every 200 on 50 held-out missions.
experiment:
  name: paper
  episodes: 10000
  eval_every: 200
  eval_episodes: 50
  stop_after: null  # end the session early (time-boxed jobs); resume continues
