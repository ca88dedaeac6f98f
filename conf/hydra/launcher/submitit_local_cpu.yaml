# submitit's local executor (what the SLURM launcher runs through, without a cluster).
defaults:
  - submitit_local
timeout_min: 60
cpus_per_task: 1
gpus_per_node: 0
nodes: 1
