# lgpmarl training: `python train.py agents=3 reward=mu`. Every key is described in lgpmarl/config.py.
defaults:
  - train_schema          # typed schema: unknown keys and wrong types fail at start-up
  - benchmark: algae      # ground truth: algae | wqp
  - reward: mu            # reward: mu | sigma
  - model: lean           # Q-network: lean | paper
  - algo: dqn             # Double Dueling DQN hyper-parameters
  - logger: wandb         # wandb (offline by default) | csv
  - experiment: paper     # paper (10 000 missions) | quick (~15 min here) | smoke (< 1 min)
  - _self_

agents: 3          # fleet size N
seed: 0            # seed of the training missions, networks and exploration
device: auto       # auto | cpu | cuda | cuda:i
resume: null       # run directory to continue from its last checkpoint
save_buffer: false # checkpoint the replay buffer too (exact resumes, large files)

gp:
  lengthscale: 10.0      # initial RBF lengthscale (px)
  lengthscale_min: 0.5   # lengthscale bounds (px)
  lengthscale_max: 10.0
  noise: 1.0e-5          # fixed observation noise variance
  grid: 5                # log-spaced lengthscales tried at each fit (plus the current one)
  steps: 1               # Adam steps per fit after the grid start
  lr: 0.25               # Adam learning rate of the fit

hydra:
  run:
    dir: outputs/${now:%Y-%m-%d}/${now:%H-%M-%S}_${benchmark.name}_n${agents}_${reward.kind}
  sweep:
    dir: multirun/${now:%Y-%m-%d}/${now:%H-%M-%S}
    subdir: ${hydra.job.num}_${benchmark.name}_n${agents}_${reward.kind}
  job:
    chdir: false
