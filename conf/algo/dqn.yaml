# Double Dueling DQN with prioritised replay (the paper's Table of learning parameters).
defaults:
  - algo_schema
num_envs: 16          # missions stepped at once by the collector
lr: 1.0e-4            # Adam learning rate
gamma: 0.99           # discount
n_steps: 1            # n-step TD targets (the paper: 1-step)
batch_size: 64        # transitions per gradient step
buffer_size: 500000   # per-agent transitions kept
alpha: 0.2            # prioritisation exponent
beta: 0.4             # initial importance-sampling exponent (annealed to 1)
beta_fraction: 0.9    # fraction of training over which beta reaches 1
priority_eps: 1.0e-6  # added to |td error|
eps_init: 1.0         # epsilon: random action values with this probability...
eps_end: 0.05         # ...falling to this...
eps_fraction: 0.5     # ...over this fraction of training
learning_starts: 100  # missions collected before the first gradient step
train_every: 10       # one gradient step per this many mission-steps
tau: 0.001            # soft target update rate
grad_clip: 10.0       # max gradient norm
double_dqn: true      # double DQN targets
loss: l2              # l2 | smooth_l1
