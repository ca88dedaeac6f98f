agents: 3
seed: 0
device: cpu
resume: null
save_buffer: false
benchmark:
  name: algae
  map: 58x38
  max_steps: 50
reward:
  kind: mu
gp:
  lengthscale: 10.0
  lengthscale_min: 0.5
  lengthscale_max: 10.0
  noise: 1.0e-05
  grid: 5
  steps: 1
  lr: 0.25
model:
  name: lean
  convs:
  - - 16
    - 5
    - 1
  - - 32
    - 3
    - 2
  - - 32
    - 3
    - 2
  hidden:
  - 256
  - 256
  - 256
  head: 64
algo:
  num_envs: 16
  lr: 0.0001
  gamma: 0.99
  batch_size: 64
  buffer_size: 500000
  alpha: 0.2
  beta: 0.4
  beta_fraction: 0.9
  priority_eps: 1.0e-06
  eps_init: 1.0
  eps_end: 0.05
  eps_fraction: 0.5
  learning_starts: 16
  train_every: 10
  tau: 0.001
  grad_clip: 10.0
  double_dqn: true
  loss: l2
logger:
  backend: csv
  mode: offline
  project: lgpmarl
  group: null
  progress: false
experiment:
  name: paper
  episodes: 48
  eval_every: 48
  eval_episodes: 4
  stop_after: null
