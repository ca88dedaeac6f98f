# SLURM clusters: `python train.py -m hydra/launcher=slurm hydra.launcher.partition=gpu agents=1,2,3`.
defaults:
  - submitit_slurm
timeout_min: 240
cpus_per_task: 8
gpus_per_node: 1
tasks_per_node: 1
mem_gb: 32
nodes: 1
partition: null
