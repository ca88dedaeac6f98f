# lgpmarl evaluation: `python evaluate.py benchmark=algae agents=3 planners=[dqn,lmpp,rwpp,pso]
#   checkpoint=<run dir> episodes=300 out=results/algae_n3`. Keys are described in lgpmarl/config.py.
defaults:
  - eval_schema
  - benchmark: algae            # algae | wqp (the training groups: map and budget come with it)
  - reward: mu                  # reward computed in the rollouts (the metrics do not depend on it)
  - _self_

agents: 3                       # fleet size
planners: [lmpp, rwpp, pso]     # any of dqn, lmpp, rwpp, pso (dqn needs checkpoint)
checkpoint: null                # run dir / checkpoint file, or a list of them, for dqn
episodes: 300                   # held-out missions per planner, identical for all planners
num_envs: 50                    # missions stepped at once
seed: 0                         # held-out mission stream
device: auto                    # auto | cpu | cuda
out: results/${benchmark.name}_n${agents}   # output folder

hydra:
  run:
    dir: ${out}/.hydra_run
  job:
    chdir: false
