# Submitit's local executor: the Slurm path (pickled jobs, one process each) without a
# cluster, for checking a sweep before submitting it. Select with
# hydra/launcher=submitit_local_check.
defaults:
  - submitit_local
  - _self_

timeout_min: 60
cpus_per_task: 1
tasks_per_node: 1
nodes: 1
submitit_folder: ${hydra.sweep.dir}/.submitit/%j
