# lgpmarl training: `python train.py agents=3 reward=mu`. Every key, its default and its range are
# defined once, in lgpmarl/config.py (TrainConfig and the group schemas); the group files below
# override only what differs from those defaults.
defaults:
  - train_schema          # typed schema: unknown keys, wrong types and bad values fail at start-up
  - benchmark: algae      # ground truth: algae | wqp
  - reward: mu            # reward: mu | sigma
  - gp: fast              # the local GPs: fast (closed-form solver) | gpytorch (GPyTorch exact inference)
  - observation: centred  # what an agent sees: centred (with trail and coverage) | paper
  - model: lean           # Q-network sizes: lean | paper
  - algo: dqn             # Double Dueling DQN hyper-parameters
  - logger: wandb         # wandb (offline by default) | csv
  - experiment: paper     # paper (10 000 missions) | quick (~15 min here) | smoke (< 1 min)
  - _self_

hydra:
  run:
    dir: outputs/${now:%Y-%m-%d}/${now:%H-%M-%S}_${benchmark.name}_n${agents}_${reward.kind}
  sweep:
    dir: multirun/${now:%Y-%m-%d}/${now:%H-%M-%S}
    subdir: ${hydra.job.num}_${benchmark.name}_n${agents}_${reward.kind}
  job:
    chdir: false
