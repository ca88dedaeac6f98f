# lgpmarl evaluation: `python evaluate.py benchmark=algae agents=3 planners=[dqn,lmpp,rwpp,pso]
#   checkpoint=<run dir> episodes=300 out=results/algae_n3`. Every key, its default and its range
#   are defined once, in lgpmarl/config.py (EvalConfig).
defaults:
  - eval_schema
  - benchmark: algae            # algae | wqp (the training groups: map and budget come with it)
  - reward: mu                  # reward computed in the rollouts (the metrics do not depend on it)
  - _self_

hydra:
  run:
    dir: ${out}/.hydra_run
  job:
    chdir: false
